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


_GEOMETRY_PROBE = """
import sys
import numpy as np
import calibtool.frontend.motion, calibtool.geometry
T = calibtool.geometry.make_T(np.eye(3), [1.0, 2.0, 3.0])  # a matrix: no scipy asked
print("scipy.spatial" in sys.modules, T[:3, 3].tolist())
from scipy.spatial.transform import Rotation
T = calibtool.geometry.make_T(Rotation.from_euler("z", 0.5), [0.0, 0.0, 0.0])  # a Rotation still works
print(round(float(T[1, 0]), 6), calibtool.frontend.motion.rotvecs(T[:3, :3])[0].round(6).tolist())
"""


def test_the_geometry_and_motion_helpers_import_scipys_rotations_only_where_used() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", _GEOMETRY_PROBE], env=env, capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.split("\n")[:2] == ["False [1.0, 2.0, 3.0]", "0.479426 [0.0, 0.0, 0.5]"]
