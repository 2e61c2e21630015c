"""What ``calibtool --help`` loads: the command line only, no numeric or robotics library."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "open3d", "gtsam", "kiss_icp", "rosbags", "mcap")

_PROBE = """
import runpy, sys
sys.argv = ["calibtool", *{args!r}]
try:
    runpy.run_module("calibtool", run_name="__main__")
except SystemExit:
    pass
sys.stderr.write(",".join(m for m in {heavy!r} if m in sys.modules))
"""


@pytest.mark.parametrize("args", [["--help"], ["solve", "--help"], ["plan-next", "--help"]])
def test_help_loads_no_heavy_library(args: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(args=args, heavy=HEAVY)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert "Usage" in out.stdout
    assert out.stderr == ""
