"""Small simulated logs for tests that solve many times: 6 s of the quick figure-eight in the room,
with the tiny sensors of ``bench/_common.py`` (a solve takes about 0.7 s)."""

from __future__ import annotations

import sys
from pathlib import Path

_BENCH = str(Path(__file__).resolve().parents[1] / "bench")
if _BENCH not in sys.path:
    sys.path.insert(0, _BENCH)

from _common import QUICK_FIG8, TINY_SENSORS  # noqa: E402


def tiny_logs(directory: Path, seeds: range | list[int]) -> list[Path]:
    """One log per seed, ``directory``/log<seed>."""
    from calibtool.pipeline.simulate import simulate

    out = []
    for k in seeds:
        path = directory / f"log{k}"
        overrides = {"sensors": TINY_SENSORS}
        simulate("room", "jeeves", QUICK_FIG8, path, seed=k, duration_s=6.0, robot_overrides=overrides)
        out.append(path)
    return out
