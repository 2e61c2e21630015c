"""The committed sample logs: present, small, readable, consistent with their scenario files and
reproducible from them (regenerate with ``make sample-logs``)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from calibtool.pipeline.simulate import default_log_path, log_size_bytes, simulate_scenario
from calibtool.sim.loading import load_scenario
from calibtool.sim.truth import load_truth, load_tum

ROOT = Path(__file__).resolve().parents[2]
SAMPLES_DIR = ROOT / "sample_logs"
SCENARIOS = ("jeeves_room_fig8", "jeeves_room_straight", "jeeves_corridor")
REGENERATE = "regenerate with `make sample-logs` (sample_logs/make_samples.py)"


def _logs() -> list[tuple[str, str, Path]]:
    out = []
    for name in SCENARIOS:
        spec, _ = load_scenario(name)
        for fmt in spec.formats:
            out.append((name, fmt, default_log_path(SAMPLES_DIR / spec.name, fmt)))
    return out


def test_sample_set_and_sizes() -> None:
    logs = _logs()
    assert any(fmt == "bag" for _, fmt, _ in logs), "one sample must also be a ROS 1 bag"
    for _, _, log in logs:
        assert log.exists(), f"{log} missing; {REGENERATE}"
        files = sorted(log.rglob("*")) if log.is_dir() else [log]
        for f in files:
            assert f.stat().st_size < 5_000_000, f"{f} is over 5 MB"
    total = sum(f.stat().st_size for f in SAMPLES_DIR.rglob("*") if f.is_file())
    assert total <= 15_000_000, f"sample_logs holds {total / 1e6:.1f} MB > 15 MB"
    readme = (SAMPLES_DIR / "README.md").read_text()
    for name, _, log in logs:
        assert log.name in readme and f"configs/sim/scenarios/{name}.yaml" in readme


@pytest.mark.parametrize(("name", "fmt", "log"), _logs(), ids=lambda v: str(v) if isinstance(v, str) else "")
def test_sample_reads_and_matches_its_truth(name: str, fmt: str, log: Path) -> None:
    from rosbags.highlevel import AnyReader

    spec, _ = load_scenario(name)
    truth = load_truth(log.with_name(log.name + ".truth.yaml"))
    assert truth["seed"] == spec.seed and truth["scenario"]["name"] == spec.name
    assert truth["scenario"]["format"] == fmt
    with AnyReader([log]) as r:
        topics = {c.topic: c.msgtype for c in r.connections}
        duration_s = r.duration * 1e-9
        n_clouds = sum(c.msgcount for c in r.connections if c.msgtype == "sensor_msgs/msg/PointCloud2")
    assert {
        "/tf_static",
        "/tf",
        "/odom",
        "/joint_states",
        "/re05/points",
        "/kinect/depth/points",
        "/xtion/depth/points",
    } <= set(topics)
    assert n_clouds > 100
    assert duration_s == pytest.approx(truth["scenario"]["duration_s"], abs=0.05)
    stamps, Ts = load_tum(log.parent / truth["trajectory_tum"])
    yaw = np.unwrap(np.arctan2(Ts[:, 1, 0], Ts[:, 0, 0]))
    if name == "jeeves_room_straight":  # degenerate on purpose: never turns
        assert np.abs(yaw).max() < 1e-9 and np.ptp(Ts[:, 1, 3]) < 1e-9 and np.ptp(Ts[:, 0, 3]) > 3.0
    if name == "jeeves_room_fig8":  # 30-60 s, turns both ways
        assert 30 <= duration_s <= 60
        w = np.diff(yaw) / np.diff(stamps * 1e-9)
        assert w.max() > 0.5 and w.min() < -0.5
        assert np.ptp(Ts[:, 1, 3]) > 3.0


def _digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def test_sample_is_reproducible(tmp_path: Path) -> None:
    """The ROS 1 sample regenerates to the same bytes (the MCAP ones embed the rosbags version)."""
    name = "jeeves_room_straight"
    committed = SAMPLES_DIR / f"{name}.bag"
    s = simulate_scenario(name, tmp_path / f"{name}.bag", fmt="bag")
    assert log_size_bytes(s.log_path) == log_size_bytes(committed), REGENERATE
    assert _digest(s.log_path) == _digest(committed), REGENERATE
    assert s.truth_path.read_bytes() == committed.with_name(committed.name + ".truth.yaml").read_bytes(), (
        REGENERATE
    )
