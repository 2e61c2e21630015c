"""The figures of ``report.html``, each rendered to PNG bytes with matplotlib's Agg canvas.

matplotlib is imported inside the functions (``--help`` and library imports stay fast) and pyplot is
never used, so no global figure state or interactive backend is involved. Each ``*_figure``
function returns the matplotlib Figure (on an Agg canvas) and each ``*_png`` its PNG bytes, both None
when the result holds no data for its figure.

What the drawing costs (measured, bench/README.md): the margins are fixed in inches, not found by a
layout engine, which measures every text on an extra draw of the figure; tick labels are plain text
(a log axis' default ``10^k`` labels go through mathtext); a histogram is one outline
(``stairs``), not a patch per bin; and the map is an image of cells of :data:`MAP_CELL_PX` pixels
(:mod:`calibtool.report.top_down`), not a marker per point.
"""

from __future__ import annotations

import io
import math
import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.report.top_down import Grid, count_per_cell, fit_grid, latest_per_cell
from calibtool.result import CalibrationResult, Observability, ParameterValue, display_value

DPI = 100
MAP_CELL_PX = 2
"""Side of a map cell in pixels: about the 0.5 pt² markers (1.5 pt edge) the map was drawn with."""
UNTIMED_ALPHA = 0.4
"""Opacity of one map point when the map has no times: a cell of k points is 1 - (1 - UNTIMED_ALPHA)^k
opaque, as k overlapping markers of this opacity."""
VERDICT_COLOURS: dict[Observability | None, str] = {
    Observability.OBSERVABLE: "tab:green",
    Observability.WEAK: "tab:orange",
    Observability.UNOBSERVABLE: "tab:gray",
    None: "tab:blue",
}
SMALL_PANEL_TICKS = 5
"""At most this many intervals between the ticks of a histogram panel (matplotlib's automatic
choice puts 7-9 on them; each tick is five artists, a quarter of the residual figure's time)."""
# margins in inches: tick labels and an axis label on the left and at the bottom, a title on top
_LEFT_IN, _RIGHT_IN, _BOTTOM_IN, _TOP_IN = 0.85, 0.25, 0.6, 0.4
_WGAP_IN, _HGAP_IN = 0.85, 0.95


def _figure(width_in: float, height_in: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _gridspec(
    fig: Any,
    rows: int,
    cols: int,
    *,
    left_in: float = _LEFT_IN,
    right_in: float = _RIGHT_IN,
    bottom_in: float = _BOTTOM_IN,
    top_in: float = _TOP_IN,
    wgap_in: float = _WGAP_IN,
    hgap_in: float = _HGAP_IN,
    **kwargs: Any,
) -> Any:
    """A rows x cols GridSpec of ``fig`` with margins and gaps in inches (``kwargs``: ratios)."""
    width_in, height_in = fig.get_size_inches()
    ax_w = max((width_in - left_in - right_in - (cols - 1) * wgap_in) / cols, 0.1)
    ax_h = max((height_in - top_in - bottom_in - (rows - 1) * hgap_in) / rows, 0.1)
    return fig.add_gridspec(
        rows,
        cols,
        left=left_in / width_in,
        right=1.0 - right_in / width_in,
        bottom=bottom_in / height_in,
        top=1.0 - top_in / height_in,
        wspace=wgap_in / ax_w,
        hspace=hgap_in / ax_h,
        **kwargs,
    )


def _axes_grid(fig: Any, rows: int, cols: int, *, share: bool = False, **kwargs: Any) -> NDArray[Any]:
    """(rows, cols) axes on :func:`_gridspec` (``kwargs``), sharing x and y when ``share``."""
    gs = _gridspec(fig, rows, cols, **kwargs)
    return np.asarray(gs.subplots(squeeze=False, sharex=share, sharey=share))


def _titles(ax: Any, title: str, xlabel: str, ylabel: str, **title_kwargs: Any) -> None:
    """Title and axis labels; the title at a fixed height (its automatic placement measures the
    axes' whole tight box on every draw)."""
    ax.set_title(title, y=1.0, **title_kwargs)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def _plain_log_ticks(ax: Any) -> None:
    """Plain-text labels on the log y axis of ``ax`` (0.01, 2e-3), not mathtext's 10^k, and minor
    ticks at 2 and 5 in each decade (a tick is five artists; 2 to 9 made most of a panel's cost)."""
    from matplotlib.ticker import LogFormatter, LogLocator

    ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
    ax.yaxis.set_major_formatter(LogFormatter())
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


def _png(fig: Any | None) -> bytes | None:
    if fig is None:
        return None
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def trajectories_figure(result: CalibrationResult) -> Any | None:
    """Top-down x-y of every trajectory in ``odom``: colour per log, line style per label."""
    if not result.trajectories:
        return None
    fig = _figure(7.0, 6.0)
    ax = _axes_grid(fig, 1, 1)[0, 0]
    logs = sorted({t.name for t in result.trajectories})
    styles = {"optimized": "-", "wheel_odometry": "--"}
    for t in result.trajectories:
        xy = t.T_odom_base[:, :2, 3]
        colour = f"C{logs.index(t.name) % 10}"
        ax.plot(
            xy[:, 0], xy[:, 1], styles.get(t.label, ":"), color=colour, lw=1.2, label=f"{t.name} {t.label}"
        )
        if len(xy):
            ax.plot(xy[0, 0], xy[0, 1], "o", color=colour, ms=4)
    _titles(ax, "base_link trajectories (o = start)", "x [m] (odom)", "y [m] (odom)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def _drop_floor(points: NDArray[np.float32]) -> NDArray[np.bool_]:
    """Mask of the points off the floor (the floor would fill a top-down view); see
    :func:`calibtool.report.map_consistency.floor_mask`."""
    from calibtool.report.map_consistency import floor_mask

    return floor_mask(points)


def _map_panel(
    ax: Any,
    grid: Grid,
    pts_xy: NDArray[np.float32],
    times: NDArray[np.float32] | None,
    t_max: float,
    colour: str,
) -> Any:
    """Draw one sensor's map as an image on ``grid``; returns the image (colour-mapped by time
    when ``times`` are given)."""
    from matplotlib.colors import to_rgb

    common = {"origin": "lower", "extent": grid.extent_m, "interpolation": "nearest", "aspect": "equal"}
    if times is not None:
        latest = np.ma.masked_invalid(latest_per_cell(grid, pts_xy, times))
        return ax.imshow(latest, cmap="viridis", vmin=0.0, vmax=t_max, **common)
    rgba = np.zeros((*grid.shape, 4))
    rgba[..., :3] = to_rgb(colour)
    rgba[..., 3] = 1.0 - (1.0 - UNTIMED_ALPHA) ** count_per_cell(grid, pts_xy)
    return ax.imshow(rgba, **common)


def map_figure(result: CalibrationResult) -> Any | None:
    """Top-down map in ``odom``, a row per sensor, built with the initial extrinsics on the wheel
    odometry (left) and the calibrated ones on the optimized trajectory (right). Points are coloured
    by their keyframe's time since the log start (one colour bar; a map cell shows its latest point):
    later passes on earlier ones show a consistent map. Without times, each sensor has one colour."""
    data = result.report_data
    if data is None or not (data.map_before or data.map_after):
        return None
    sensors = sorted(set(data.map_before) | set(data.map_after))
    timed = [t for t in data.map_times_s.values() if len(t)]
    t_max = max((float(np.max(t)) for t in timed), default=0.0)
    panels = (
        (data.map_before, "before", "initial extrinsics, wheel odometry"),
        (data.map_after, "after", "calibrated"),
    )
    keep = {(i, n): _drop_floor(clouds[n]) for i, (clouds, _, _) in enumerate(panels) for n in clouds}
    width_in, height_in = 12.0, 0.8 + 5.2 * len(sensors)
    fig = _figure(width_in, height_in)
    axes = _axes_grid(fig, len(sensors), 2, right_in=1.3, top_in=0.65, hgap_in=1.2, share=True)
    box = axes[0, 0].get_position()  # a panel's room (figure fractions), before the equal aspect
    grid = fit_grid(
        [panels[i][0][n][k, :2] for (i, n), k in keep.items()],
        box.width * width_in * DPI / MAP_CELL_PX,
        box.height * height_in * DPI / MAP_CELL_PX,
    )
    image = None
    for row, name in zip(axes, sensors, strict=True):
        times = data.map_times_s.get(name)
        for i, (ax, (clouds, when, how)) in enumerate(zip(row, panels, strict=True)):
            if name in clouds:
                k = keep[(i, name)]
                drawn = _map_panel(
                    ax,
                    grid,
                    clouds[name][k, :2],
                    None if times is None else times[k],
                    t_max,
                    f"C{sensors.index(name) % 10}",
                )
                image = drawn if times is not None else image
            _titles(ax, f"{name} {when}:\n{how} (floor removed)", "x [m] (odom)", "y [m] (odom)")
            ax.grid(alpha=0.3)
    if image is not None:
        cax = fig.add_axes((1.0 - 1.05 / width_in, 0.2, 0.2 / width_in, 0.6))
        fig.colorbar(image, cax=cax, label="keyframe time since the log start [s]")
    return fig


def residuals_figure(result: CalibrationResult) -> Any | None:
    """Histogram of the final residuals of each factor type."""
    data = result.report_data
    if data is None or not data.residuals:
        return None
    n = len(data.residuals)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = _figure(4.0 * cols, 3.2 * rows)
    gs = _gridspec(fig, rows, cols, left_in=0.65, wgap_in=0.7, top_in=0.5, hgap_in=1.0)
    for i, (name, values) in enumerate(data.residuals.items()):
        ax = fig.add_subplot(gs[i // cols, i % cols])
        unit = data.residual_units.get(name, "whitened")
        title = f"{name}:\nno finite residuals"
        finite = values[np.isfinite(values)]
        if len(finite):
            counts, edges = np.histogram(finite, bins=int(np.clip(np.sqrt(len(finite)), 10, 60)))
            ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.8)
            ax.set_ylim(0.0, 1.05 * max(int(counts.max()), 1))
            rms = float(np.sqrt(np.mean(finite**2)))
            title = f"{name}:\nN={len(finite)}, RMS={rms:.3g}"
        _titles(ax, title, f"residual [{unit}]", "count", fontsize="medium")
        ax.locator_params(nbins=SMALL_PANEL_TICKS)
    return fig


def _sigma_groups(result: CalibrationResult) -> dict[str, list[ParameterValue]]:
    groups: dict[str, list[ParameterValue]] = {}
    for p in result.parameters():
        if p.sigma is not None and p.verdict is not Observability.NOT_ESTIMATED:  # held: no uncertainty
            groups.setdefault(display_value(1.0, p.unit)[1] or "unitless", []).append(p)
    return groups


def _sigma_panel(ax: Any, params: list[ParameterValue], unit: str, result: CalibrationResult) -> None:
    data = result.report_data
    sigmas = [max(display_value(p.sigma or 0.0, p.unit)[0], 1e-12) for p in params]
    tols = [None if data is None else data.tolerance(p.owner, p.name) for p in params]
    shown_tols = [display_value(t, p.unit)[0] for t, p in zip(tols, params, strict=True) if t is not None]
    bars = ax.bar(range(len(params)), sigmas, color=[VERDICT_COLOURS[p.verdict] for p in params])
    with_tol = [
        (i, display_value(t, p.unit)[0])
        for i, (p, t) in enumerate(zip(params, tols, strict=True))
        if t is not None
    ]
    if with_tol:  # one collection for every tolerance line
        at, level = np.array(with_tol).T
        ax.hlines(level, at - 0.45, at + 0.45, colors="red", lw=2)
    for i, (p, bar) in enumerate(zip(params, bars, strict=True)):
        if p.verdict is Observability.UNOBSERVABLE:
            bar.set_hatch("//")
            ax.annotate("unobs.", (i, sigmas[i]), ha="center", va="bottom", fontsize="x-small")
    ax.set_yscale("log")
    _plain_log_ticks(ax)
    values = sigmas + [t for t in shown_tols if t > 0]
    ax.set_ylim(min(values) / 3.0, max(values) * 3.0)
    ax.set_xticks(
        range(len(params)),
        [p.label for p in params],
        rotation=_LABEL_ROTATION_DEG,
        ha="right",
        fontsize="small",
    )
    ax.set_ylabel(f"sigma [{unit}]")
    ax.grid(axis="y", which="both", alpha=0.3)


_LABEL_ROTATION_DEG = 60.0


def _rotated_extent_in(fig: Any, labels: Sequence[str], size: str) -> tuple[float, float]:
    """(width, height) in inches of the widest of ``labels`` at font ``size``, turned by
    :data:`_LABEL_ROTATION_DEG` (the room the sigma panels' parameter names take)."""
    from matplotlib.font_manager import FontProperties

    renderer = fig.canvas.get_renderer()
    prop = FontProperties(size=size)
    w, h = max(renderer.get_text_width_height_descent(t, prop, ismath=False)[:2] for t in labels)
    a = math.radians(_LABEL_ROTATION_DEG)
    return (w * math.cos(a) + h * math.sin(a)) / DPI, (w * math.sin(a) + h * math.cos(a)) / DPI


def sigmas_figure(result: CalibrationResult) -> Any | None:
    """Each parameter's sigma (bars, log scale) against its tolerance (red lines), a panel per unit."""
    groups = _sigma_groups(result)
    if not groups:
        return None
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    counts = [len(g) for g in groups.values()]
    fig = _figure(max(7.0, 0.5 * sum(counts) + 1.5 * len(groups)), 5.0)
    label_w_in, label_h_in = _rotated_extent_in(fig, [p.label for g in groups.values() for p in g], "small")
    axes = _axes_grid(
        fig,
        1,
        len(groups),
        left_in=max(_LEFT_IN, label_w_in),
        bottom_in=label_h_in + 0.25,
        top_in=0.45,
        width_ratios=[c + 1 for c in counts],
    ).ravel()
    for ax, (unit, params) in zip(axes, groups.items(), strict=True):
        _sigma_panel(ax, params, unit, result)
    handles: list[Any] = [
        Patch(color=c, label=v.value if v else "not assessed") for v, c in VERDICT_COLOURS.items()
    ]
    handles.append(Line2D([], [], color="red", lw=2, label="tolerance"))
    fig.legend(handles=handles, fontsize="small", ncols=len(handles), loc="upper center")
    return fig


def convergence_figure(result: CalibrationResult) -> Any | None:
    """Cost and parameter change per solver iteration (log scale where positive)."""
    from matplotlib.ticker import MaxNLocator

    keys = [k for k in ("cost", "param_change") if any(k in c for c in result.convergence)]
    if not keys:
        return None
    fig = _figure(10.0, 3.6)
    axes = _axes_grid(fig, 1, len(keys), left_in=0.9, wgap_in=0.9).ravel()
    for ax, key in zip(axes, keys, strict=True):
        rows = [c for c in result.convergence if c.get(key) is not None]
        it = [c.get("iteration", i) for i, c in enumerate(rows)]
        values = np.array([float(c[key]) for c in rows])
        ax.plot(it, values, "o-", ms=3)
        if len(values) and np.all(values > 0):
            ax.set_yscale("log")
            _plain_log_ticks(ax)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        _titles(ax, key.replace("_", " "), "iteration", key.replace("_", " "))
        ax.grid(alpha=0.3)
    return fig


def trajectories_png(result: CalibrationResult) -> bytes | None:
    """:func:`trajectories_figure` as PNG bytes."""
    return _png(trajectories_figure(result))


def map_png(result: CalibrationResult) -> bytes | None:
    """:func:`map_figure` as PNG bytes."""
    return _png(map_figure(result))


def residuals_png(result: CalibrationResult) -> bytes | None:
    """:func:`residuals_figure` as PNG bytes."""
    return _png(residuals_figure(result))


def sigmas_png(result: CalibrationResult) -> bytes | None:
    """:func:`sigmas_figure` as PNG bytes."""
    return _png(sigmas_figure(result))


def convergence_png(result: CalibrationResult) -> bytes | None:
    """:func:`convergence_figure` as PNG bytes."""
    return _png(convergence_figure(result))


FIGURES: tuple[tuple[str, str, Callable[[CalibrationResult], bytes | None]], ...] = (
    ("trajectories", "Trajectories, top-down: optimized against wheel odometry", trajectories_png),
    ("map", "Map, top-down, per sensor and coloured by time: before and after calibration", map_png),
    ("residuals", "Final residuals per factor type", residuals_png),
    ("sigmas", "Each parameter's sigma against its tolerance", sigmas_png),
    ("convergence", "Convergence: cost and parameter change per iteration", convergence_png),
)


RENDER_ORDER = ("map", "residuals", "sigmas", "trajectories", "convergence")
"""Costliest first (the sample figure-eight, CPU seconds at load 4: 0.66, 0.50, 0.45, 0.13,
0.13), so that ``jobs`` processes finish together."""

_FORKED: list[CalibrationResult] = []


def render_figures(
    result: CalibrationResult, keys: Sequence[str] | None = None, jobs: int = 1
) -> dict[str, bytes | None]:
    """PNG bytes (or None: no data) of each figure in :data:`FIGURES`, or only of ``keys``.

    jobs: figures rendered at once, each in a forked process (Agg is single-threaded; two cores
    render the five figures in about the time of the costliest two); the bytes do not depend on it.
    """
    wanted = [key for key, _, _ in FIGURES if keys is None or key in keys]
    jobs = min(jobs, len(wanted))
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return {key: _render(result, key) for key in wanted}
    import matplotlib.backends.backend_agg
    import matplotlib.figure

    del matplotlib  # imported here once, inherited by the workers

    order = sorted(wanted, key=lambda k: RENDER_ORDER.index(k) if k in RENDER_ORDER else len(RENDER_ORDER))
    _FORKED[:] = [result]
    try:
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            pngs = dict(zip(order, pool.map(_render_forked, order, chunksize=1), strict=True))
    finally:
        _FORKED.clear()
    return {key: pngs[key] for key in wanted}


def _render(result: CalibrationResult, key: str) -> bytes | None:
    return next(fn for k, _, fn in FIGURES if k == key)(result)


def _render_forked(key: str) -> bytes | None:
    return _render(_FORKED[0], key)
