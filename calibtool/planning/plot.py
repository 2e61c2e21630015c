"""The figure of a plan: the map with the path and what it will see, and the uncertainty it removes.

matplotlib is imported inside the function and drawn on an Agg canvas (no pyplot, no global figure
state), as in :mod:`calibtool.report.plots`.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibtool.files import write_atomic
from calibtool.planning.candidates import Rollout
from calibtool.planning.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from calibtool.planning.plan_file import PlanStart

#: grey level of each cell value in the map
CELL_GREY = {FREE: 0.96, OCCUPIED: 0.15, UNKNOWN: 0.62}
#: ratio drawn for a sigma with no finite value (nothing known about the parameter)
_NO_INFORMATION_RATIO = 1e3


def _start_pose(start: PlanStart | Sequence[float]) -> tuple[float, float, float]:
    if isinstance(start, PlanStart):
        return float(start.xy_m[0]), float(start.xy_m[1]), float(start.yaw_rad)
    x, y, yaw = (float(v) for v in start)
    return x, y, yaw


def _map_panel(
    ax: Any,
    grid: OccupancyGrid,
    ro: Rollout | None,
    planes_xy: Sequence[ArrayLike],
    start: tuple[float, float, float],
    fig: Any,
) -> None:
    from matplotlib.collections import LineCollection

    grey = np.full(grid.shape, CELL_GREY[UNKNOWN])
    grey[grid.cells == FREE] = CELL_GREY[FREE]
    grey[grid.cells == OCCUPIED] = CELL_GREY[OCCUPIED]
    ax.imshow(
        grey,
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=grid.extent_xy_m,
        interpolation="nearest",
    )
    segments = [np.asarray(s, dtype=float).reshape(2, 2) for s in planes_xy]
    if segments:
        ax.add_collection(LineCollection(segments, colors="tab:red", linewidths=2.5, label="planes seen"))
    if ro is not None and len(ro.t_s) > 1:
        pts = ro.xy_m.reshape(-1, 1, 2)
        path = LineCollection(
            list(np.concatenate([pts[:-1], pts[1:]], axis=1)), cmap="viridis", linewidths=2.0
        )
        path.set_array(ro.t_s[:-1])
        ax.add_collection(path)
        fig.colorbar(path, ax=ax, label="t [s] along the plan", shrink=0.8)
        ax.plot(*ro.xy_m[-1], "s", color="tab:purple", ms=6, label="end")
    x, y, yaw = start
    arrow = 0.4
    ax.annotate(
        "",
        xy=(x + arrow * math.cos(yaw), y + arrow * math.sin(yaw)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": "tab:orange", "lw": 2.0},
    )
    ax.plot(x, y, "o", color="tab:orange", ms=6, label="start")
    ax.set(xlabel="x [m] (odom)", ylabel="y [m] (odom)")
    ax.set_title("next drive (free light, occupied dark)", y=1.0)  # a fixed y: no layout pass
    ax.set_aspect("equal")
    ax.legend(fontsize="small", loc="upper right")


def _sigma_panel(
    ax: Any,
    current_sigma: Mapping[str, float],
    predicted_sigma: Mapping[str, float],
    tolerances: Mapping[str, float],
) -> None:
    from matplotlib.ticker import NullLocator

    labels = [k for k in tolerances if k in current_sigma or k in predicted_sigma]

    def ratios(sigma: Mapping[str, float]) -> list[float]:
        out = []
        for k in labels:
            v = sigma.get(k, math.nan)
            out.append(v / tolerances[k] if math.isfinite(v) else _NO_INFORMATION_RATIO)
        return out

    x = np.arange(len(labels))
    width = 0.4
    for offset, sigma, colour, name in (
        (-width / 2, current_sigma, "tab:gray", "now"),
        (width / 2, predicted_sigma, "tab:blue", "after the plan"),
    ):
        heights = ratios(sigma)
        ax.bar(x + offset, heights, width, color=colour, label=name)
        for xi, h in zip(x, heights, strict=True):
            if h == _NO_INFORMATION_RATIO:
                ax.text(xi + offset, h, "no data", ha="center", va="bottom", fontsize="x-small")
    ax.axhline(1.0, color="tab:red", lw=1.2, label="tolerance")
    ax.set_yscale("log")
    ax.yaxis.set_minor_locator(NullLocator())  # the decades only: each tick is drawn and measured
    ax.set_xticks(x, labels, rotation=60, ha="right", fontsize="small")
    ax.set(ylabel="sigma / tolerance")
    ax.set_title("uncertainty per parameter (below 1: within tolerance)", y=1.0)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize="small")


def plot_plan(
    path_png: Path | str,
    grid: OccupancyGrid,
    ro: Rollout | None,
    planes_xy: Sequence[ArrayLike],
    start: PlanStart | Sequence[float],
    current_sigma: Mapping[str, float],
    predicted_sigma: Mapping[str, float],
    tolerances: Mapping[str, float],
) -> Path:
    """Write the plan's figure to ``path_png`` (atomically) and return the path.

    Args:
        grid: the occupancy map (free light, occupied dark, unknown grey).
        ro: the plan's rollout, drawn coloured by time (None for a plan that drives nothing).
        planes_xy: segments (2, 2) [[x0, y0], [x1, y1]] in odom, m: the planes the drive will see.
        start: the start pose (a PlanStart, or x, y, yaw), drawn as an arrow.
        current_sigma, predicted_sigma: sigma per parameter label (``kinect.x``), SI units.
        tolerances: tolerance per label; the bars are sigma / tolerance for the labels it holds
            (an infinite or missing sigma is drawn at 1000), the line at 1 is the tolerance.

    Raises:
        OutputError: the file cannot be written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # fixed margins (room for the rotated parameter labels): a layout engine measures every text
    # and would take most of the drawing time
    fig = Figure(figsize=(13.0, 6.0), dpi=100)
    FigureCanvasAgg(fig)
    ax_map, ax_sigma = fig.subplots(1, 2, width_ratios=[1.2, 1.0])
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.3, top=0.94, wspace=0.12)
    _map_panel(ax_map, grid, ro, planes_xy, _start_pose(start), fig)
    _sigma_panel(ax_sigma, current_sigma, predicted_sigma, tolerances)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_atomic(path_png, buf.getvalue(), "plan figure")
