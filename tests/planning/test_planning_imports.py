"""What a plan-next process imports: the heavy modules it does not need stay out of its start-up."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_PROBE = """
import sys
import calibtool.cli, calibtool.pipeline.plan
from calibtool.solver.noise import kernel_width
from calibtool.solver.settings import RobustKernel
kernel_width(RobustKernel(kind="huber", width_quantile=0.95), 3)  # as every plane factor asks
import numpy as np
from calibtool.planning.grid import FREE, OccupancyGrid, clearance_map
clearance_map(OccupancyGrid(np.zeros(2), 0.1, np.full((4, 4), FREE, np.int8)))  # as every plan asks
print(",".join(m for m in ("scipy.stats", "scipy.ndimage", "matplotlib") if m in sys.modules))
"""


def test_planning_needs_neither_scipy_stats_ndimage_nor_matplotlib() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == ""
