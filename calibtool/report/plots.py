"""The figures of ``report.html``, each rendered to PNG bytes with matplotlib's Agg canvas.

matplotlib is imported inside the functions (``--help`` and library imports stay fast) and pyplot is
never used, so no global figure state or interactive backend is involved. Each function returns None
when the result holds no data for its figure.
"""

from __future__ import annotations

import io
import math
import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.result import CalibrationResult, Observability, ParameterValue, display_value

MAX_MAP_POINTS_PER_SENSOR = 20_000
VERDICT_COLOURS: dict[Observability | None, str] = {
    Observability.OBSERVABLE: "tab:green",
    Observability.WEAK: "tab:orange",
    Observability.UNOBSERVABLE: "tab:gray",
    None: "tab:blue",
}


def _figure(width_in: float, height_in: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def _png(fig: Any) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def trajectories_png(result: CalibrationResult) -> bytes | None:
    """Top-down x-y of every trajectory in ``odom``: colour per log, line style per label."""
    if not result.trajectories:
        return None
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot()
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
    ax.set(xlabel="x [m] (odom)", ylabel="y [m] (odom)", title="base_link trajectories (o = start)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return _png(fig)


def _subsample(index: NDArray[np.intp], rng: np.random.Generator) -> NDArray[np.intp]:
    """At most :data:`MAX_MAP_POINTS_PER_SENSOR` of ``index`` (sorted)."""
    if len(index) <= MAX_MAP_POINTS_PER_SENSOR:
        return index
    return np.sort(rng.choice(index, MAX_MAP_POINTS_PER_SENSOR, replace=False))


def _drop_floor(points: NDArray[np.float32]) -> NDArray[np.bool_]:
    """Mask of the points off the floor (the floor would fill a top-down view); see
    :func:`calibtool.report.map_consistency.floor_mask`."""
    from calibtool.report.map_consistency import floor_mask

    return floor_mask(points)


def map_png(result: CalibrationResult) -> bytes | None:
    """Top-down map in ``odom``, a row per sensor, built with the initial extrinsics on the wheel
    odometry (left) and the calibrated ones on the optimized trajectory (right). Points are coloured
    by their keyframe's time since the log start (one colour bar): later passes on earlier ones show
    a consistent map. Without times, each sensor has one colour."""
    data = result.report_data
    if data is None or not (data.map_before or data.map_after):
        return None
    sensors = sorted(set(data.map_before) | set(data.map_after))
    timed = [t for t in data.map_times_s.values() if len(t)]
    t_max = max((float(np.max(t)) for t in timed), default=0.0)
    fig = _figure(12.0, 0.8 + 5.2 * len(sensors))
    axes = np.atleast_2d(fig.subplots(len(sensors), 2, sharex=True, sharey=True, squeeze=False))
    panels = (
        (data.map_before, "before: initial extrinsics, wheel odometry"),
        (data.map_after, "after: calibrated"),
    )
    scatter = None
    for row, name in zip(axes, sensors, strict=True):
        times = data.map_times_s.get(name)
        for ax, (clouds, title) in zip(row, panels, strict=True):
            rng = np.random.default_rng(0)
            if name in clouds:
                keep = _drop_floor(clouds[name])
                pick = _subsample(np.flatnonzero(keep), rng)
                pts = clouds[name][pick]
                if times is not None:
                    scatter = ax.scatter(
                        pts[:, 0], pts[:, 1], s=0.5, c=times[pick], cmap="viridis", vmin=0.0, vmax=t_max
                    )
                else:
                    ax.scatter(pts[:, 0], pts[:, 1], s=0.5, alpha=0.4, color=f"C{sensors.index(name) % 10}")
            ax.set(title=f"{name} {title} (floor removed)", xlabel="x [m] (odom)", ylabel="y [m] (odom)")
            ax.set_aspect("equal", adjustable="box")
            ax.grid(alpha=0.3)
    if scatter is not None:
        fig.colorbar(scatter, ax=axes, shrink=0.6, label="keyframe time since the log start [s]")
    return _png(fig)


def residuals_png(result: CalibrationResult) -> bytes | None:
    """Histogram of the final residuals of each factor type."""
    data = result.report_data
    if data is None or not data.residuals:
        return None
    n = len(data.residuals)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = _figure(4.0 * cols, 3.2 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, (name, values) in zip(axes, data.residuals.items(), strict=False):
        unit = data.residual_units.get(name, "whitened")
        finite = values[np.isfinite(values)]
        if len(finite):
            ax.hist(finite, bins=int(np.clip(np.sqrt(len(finite)), 10, 60)), color="tab:blue", alpha=0.8)
            rms = float(np.sqrt(np.mean(finite**2)))
            ax.set_title(f"{name}: N={len(finite)}, RMS={rms:.3g}", fontsize="medium")
        else:
            ax.set_title(f"{name}: no finite residuals", fontsize="medium")
        ax.set(xlabel=f"residual [{unit}]", ylabel="count")
    for ax in axes[n:]:
        ax.set_visible(False)
    return _png(fig)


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
    for i, (p, bar, tol) in enumerate(zip(params, bars, tols, strict=True)):
        if tol is not None:
            ax.hlines(display_value(tol, p.unit)[0], i - 0.45, i + 0.45, colors="red", lw=2)
        if p.verdict is Observability.UNOBSERVABLE:
            bar.set_hatch("//")
            ax.annotate("unobs.", (i, sigmas[i]), ha="center", va="bottom", fontsize="x-small")
    ax.set_yscale("log")
    values = sigmas + [t for t in shown_tols if t > 0]
    ax.set_ylim(min(values) / 3.0, max(values) * 3.0)
    ax.set_xticks(range(len(params)), [p.label for p in params], rotation=60, ha="right", fontsize="small")
    ax.set_ylabel(f"sigma [{unit}]")
    ax.grid(axis="y", which="both", alpha=0.3)


def sigmas_png(result: CalibrationResult) -> bytes | None:
    """Each parameter's sigma (bars, log scale) against its tolerance (red lines), a panel per unit."""
    groups = _sigma_groups(result)
    if not groups:
        return None
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    counts = [len(g) for g in groups.values()]
    fig = _figure(max(7.0, 0.5 * sum(counts) + 1.5 * len(groups)), 5.0)
    axes = np.atleast_1d(fig.subplots(1, len(groups), width_ratios=[c + 1 for c in counts])).ravel()
    for ax, (unit, params) in zip(axes, groups.items(), strict=True):
        _sigma_panel(ax, params, unit, result)
    handles: list[Any] = [
        Patch(color=c, label=v.value if v else "not assessed") for v, c in VERDICT_COLOURS.items()
    ]
    handles.append(Line2D([], [], color="red", lw=2, label="tolerance"))
    fig.legend(handles=handles, fontsize="small", ncols=len(handles), loc="outside upper center")
    return _png(fig)


def convergence_png(result: CalibrationResult) -> bytes | None:
    """Cost and parameter change per solver iteration (log scale where positive)."""
    keys = [k for k in ("cost", "param_change") if any(k in c for c in result.convergence)]
    if not keys:
        return None
    fig = _figure(10.0, 3.6)
    axes = np.atleast_1d(fig.subplots(1, len(keys))).ravel()
    for ax, key in zip(axes, keys, strict=True):
        rows = [c for c in result.convergence if c.get(key) is not None]
        it = [c.get("iteration", i) for i, c in enumerate(rows)]
        values = np.array([float(c[key]) for c in rows])
        ax.plot(it, values, "o-", ms=3)
        if len(values) and np.all(values > 0):
            ax.set_yscale("log")
        ax.set(xlabel="iteration", ylabel=key.replace("_", " "), title=key.replace("_", " "))
        ax.grid(alpha=0.3)
    return _png(fig)


FIGURES: tuple[tuple[str, str, Callable[[CalibrationResult], bytes | None]], ...] = (
    ("trajectories", "Trajectories, top-down: optimized against wheel odometry", trajectories_png),
    ("map", "Map, top-down, per sensor and coloured by time: before and after calibration", map_png),
    ("residuals", "Final residuals per factor type", residuals_png),
    ("sigmas", "Each parameter's sigma against its tolerance", sigmas_png),
    ("convergence", "Convergence: cost and parameter change per iteration", convergence_png),
)


RENDER_ORDER = ("residuals", "sigmas", "map", "convergence", "trajectories")
"""Costliest first (the sample figure-eight: 1.3, 1.3, 0.5, 0.5, 0.2 s), so that ``jobs``
processes finish together."""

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
