"""bench/grr_demo.py end to end in --quick mode: report written, results independent of --jobs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

DEMO = Path(__file__).resolve().parents[1] / "bench" / "grr_demo.py"
SENSORS = ("re05", "kinect", "xtion")
LEAVES = ("x", "y", "z", "roll", "pitch", "yaw")


def _demo(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(DEMO), *args], capture_output=True, text=True, timeout=240, check=False
    )


def _estimates(out: Path) -> dict[str, object]:
    """Per run: the numbers of result.json (sensors and odometry), not its timing or provenance."""
    runs = sorted((out / "runs").iterdir())
    data = {r.name: json.loads((r / "result.json").read_text(encoding="utf-8")) for r in runs}
    return {name: {"sensors": d["sensors"], "odometry": d["odometry"]} for name, d in data.items()}


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, str, str]]:
    """The quick demo with --jobs 2, then with --jobs 1 (no charts) and --force over a partial output."""
    base = tmp_path_factory.mktemp("grr_demo")
    (base / "jobs1" / "logs").mkdir(parents=True)
    runs = {}
    for jobs, extra in (("2", ()), ("1", ("--force", "--no-charts"))):
        out = base / f"jobs{jobs}"
        proc = _demo("--quick", "--jobs", jobs, "--seed", "7", "--out", str(out), *extra)
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs[jobs] = (out, proc.stdout, proc.stderr)
    return runs


def test_quick_demo_writes_the_layout_and_a_report_of_every_sensor_parameter(quick_runs):
    out = quick_runs["2"][0]
    assert {p.name for p in out.iterdir()} == {
        *("logs", "runs", "manual", "study.yaml", "report"),
        *("batch.json", "fleet.csv", "fleet.json", "solve_config.yaml"),  # the solves ran as a batch
    }
    batch = json.loads((out / "batch.json").read_text(encoding="utf-8"))
    assert {j["group"] for j in batch["jobs"]} == {"figure8"} and len(batch["jobs"]) == 4
    assert len(list((out / "runs").iterdir())) == 4  # 2 parts x figure8 x 2 trials
    assert len(list((out / "manual").glob("*.yaml"))) == 4
    grr = json.loads((out / "report" / "grr.json").read_text(encoding="utf-8"))
    expected = {f"{s}.{leaf}" for s in SENSORS for leaf in LEAVES}
    assert expected <= set(grr["parameters"])
    for name in expected:
        entry = grr["parameters"][name]
        assert (entry["n_parts"], entry["n_operators"], entry["n_trials"]) == (2, 2, 2)
        assert set(entry["bias"]) == {"figure8", "manual"}
        assert entry["tolerance"]["width"] > 0


def test_calibtool_is_closer_to_truth_than_the_hand_measurement(quick_runs):
    grr = json.loads((quick_runs["2"][0] / "report" / "grr.json").read_text(encoding="utf-8"))
    biases = [grr["parameters"][f"{s}.{leaf}"]["bias"] for s in SENSORS for leaf in ("x", "y", "z")]
    rms = {m: sum(b[m]["mean"] ** 2 + b[m]["sd"] ** 2 for b in biases) ** 0.5 for m in ("figure8", "manual")}
    assert rms["figure8"] < rms["manual"] / 3


def test_results_do_not_depend_on_jobs(quick_runs):
    jobs2, jobs1 = (_estimates(quick_runs[j][0]) for j in ("2", "1"))
    assert list(jobs2) == list(jobs1)
    assert jobs2 == jobs1


def test_summary_lists_every_parameter_progress_and_run_time(quick_runs):
    _, stdout, stderr = quick_runs["2"]
    for name in (f"{s}.{leaf}" for s in SENSORS for leaf in LEAVES):
        assert name in stdout
    assert "total run time" in stdout
    assert "4/4 solved (0 failed, 0 running)" in stderr  # the batch's progress


def test_existing_out_is_refused_without_force(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    proc = _demo("--quick", "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--force" in proc.stderr


def test_force_does_not_replace_a_foreign_directory(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me", encoding="utf-8")
    proc = _demo("--quick", "--out", str(out), "--force")
    assert proc.returncode == 2 and "not a demo output" in proc.stderr
    assert (out / "notes.txt").read_text(encoding="utf-8") == "keep me"
