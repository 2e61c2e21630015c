"""Small simulated logs for the batch tests: 6 s of the quick figure-eight, tiny sensors (~0.7 s each)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MOTION = ROOT / "bench" / "grr_demo" / "fig8_quick.yaml"
TINY = {
    "re05": {"rate_hz": 4.0, "azimuth_steps": 120, "quantum_m": 2.0**-9},
    "kinect": {"rate_hz": 4.0, "resolution": [24, 18]},
    "xtion": {"rate_hz": 4.0, "resolution": [20, 15]},
}


@pytest.fixture(scope="session")
def small_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two good logs (seeds 0, 1) and a corrupt MCAP, in one directory."""
    from calibtool.pipeline.simulate import simulate

    d = tmp_path_factory.mktemp("batch_logs")
    logs = {}
    for k in range(2):
        out = d / f"log{k}"
        simulate("room", "jeeves", MOTION, out, seed=k, duration_s=6.0, robot_overrides={"sensors": TINY})
        logs[f"log{k}"] = out
    bad = d / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a record" * 40)
    logs["bad"] = bad
    return logs
