"""The plan figure: a PNG of the map, path, planes and start, and sigma over tolerance per parameter."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from calibtool.errors import OutputError
from calibtool.planning.candidates import rollout
from calibtool.planning.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from calibtool.planning.plan_file import PlanStart
from calibtool.planning.plot import _sigma_panel, plot_plan
from calibtool.planning.settings import PlanningLimits

CURRENT = {"kinect.x": 0.02, "kinect.yaw": 0.01, "odometry.linear_scale": math.inf}
PREDICTED = {"kinect.x": 0.005, "kinect.yaw": 0.004, "odometry.linear_scale": 0.002}
TOLERANCES = {"kinect.x": 0.01, "kinect.yaw": math.radians(0.5), "odometry.linear_scale": 0.005}


def _grid() -> OccupancyGrid:
    cells = np.full((80, 100), UNKNOWN, np.int8)
    cells[10:70, 10:90] = FREE
    cells[10, 10:90] = cells[69, 10:90] = OCCUPIED
    return OccupancyGrid(np.array([-2.5, -2.0]), 0.05, cells)


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_plot_plan_writes_a_png(tmp_path: Path):
    ro = rollout((0.0, 0.0), 0.3, [{"arc": {"radius_m": 0.8, "angle_rad": 2.0}}], PlanningLimits())
    planes = [np.array([[-2.0, -1.5], [2.0, -1.5]]), [[-2.0, 1.45], [2.0, 1.45]]]
    start = PlanStart(log="run1.mcap", xy_m=(0.0, 0.0), yaw_rad=0.3)
    out = plot_plan(tmp_path / "plan.png", _grid(), ro, planes, start, CURRENT, PREDICTED, TOLERANCES)
    assert out == tmp_path / "plan.png" and _png_size(out) == (1300, 600)
    # a plan that drives nothing: map and start only
    nothing = plot_plan(
        tmp_path / "none.png", _grid(), None, [], (0.5, 0.2, -1.0), CURRENT, CURRENT, TOLERANCES
    )
    assert _png_size(nothing) == (1300, 600)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["none.png", "plan.png"]
    with pytest.raises(OutputError, match="cannot write plan figure"):
        plot_plan(tmp_path / "no" / "p.png", _grid(), ro, planes, start, CURRENT, PREDICTED, TOLERANCES)


def test_sigma_bars_are_sigma_over_tolerance():
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    _sigma_panel(ax, CURRENT, PREDICTED, {**TOLERANCES, "re05.z": 0.01})  # re05.z has no sigma: no bar
    heights = [p.get_height() for p in ax.patches]
    assert heights == pytest.approx([2.0, 0.01 / math.radians(0.5), 1e3, 0.5, 0.004 / math.radians(0.5), 0.4])
    assert [t.get_text() for t in ax.get_xticklabels()] == list(TOLERANCES)
    assert ax.get_yscale() == "log" and ax.lines[0].get_ydata()[0] == 1.0


def test_sigma_axis_draws_the_decades_only_and_titles_stay_put():
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    _sigma_panel(ax, CURRENT, PREDICTED, TOLERANCES)
    assert len(ax.yaxis.get_minorticklocs()) == 0  # each minor tick costs a draw and a measure
    assert len(ax.yaxis.get_majorticklocs()) > 0
    assert not ax._autotitlepos  # no layout pass to place the title
