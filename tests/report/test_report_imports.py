"""What importing the report costs: matplotlib only once a figure is drawn, never a solver library."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("matplotlib", "open3d", "gtsam", "kiss_icp")

_PROBE = """
import sys
import calibtool.cli, calibtool.report, calibtool.report.plots, calibtool.report.run_dir
print(",".join(m for m in {heavy!r} if m in sys.modules))
from calibtool.report.plots import render_figures
from tests.report.conftest import make_result
render_figures(make_result(), ["convergence"])
print(",".join(m for m in {heavy!r} if m in sys.modules))
"""


def test_report_imports_matplotlib_only_to_draw_and_no_solver_library() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(heavy=HEAVY)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert out.stdout.splitlines() == ["", "matplotlib"]
