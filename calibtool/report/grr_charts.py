"""The standard six-panel Gauge R&R chart of one parameter, as a PNG (matplotlib Agg, imported lazily).

Panels: components of variation (%Contribution, %Study Var, %Tolerance), R chart by operator with
R-barbar / UCL / LCL (out-of-control ranges in red), X-bar chart by operator with its limits,
measurements by part, box plots by operator, and the operator x part interaction plot (crossed
designs only). No pyplot: a Figure with an Agg canvas, so no global backend is changed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calibtool.grr.analysis import ParameterAnalysis
from calibtool.grr.data import CrossedData
from calibtool.grr.xbar_r import ControlSeries, control_series

BAR_KEYS = (
    ("total_grr", "Gage R&R"),
    ("repeatability", "Repeat"),
    ("reproducibility", "Reprod"),
    ("part", "Part-to-Part"),
)


def _components(ax: Any, a: ParameterAnalysis) -> None:
    t = a.table
    series = [("% Contribution", t.pct_contribution), ("% Study Var", t.pct_study_var)]
    if t.pct_tolerance is not None:
        series.append(("% Tolerance", t.pct_tolerance))
    x = np.arange(len(BAR_KEYS))
    width = 0.8 / len(series)
    for i, (label, values) in enumerate(series):
        ax.bar(
            x + (i - (len(series) - 1) / 2) * width,
            [values[k] or 0.0 for k, _ in BAR_KEYS],
            width,
            label=label,
        )
    ax.set_xticks(x, [lbl for _, lbl in BAR_KEYS])
    ax.set_ylabel("percent")
    ax.set_title("Components of variation")
    ax.legend(fontsize=7)


def _by_operator_axis(ax: Any, s: ControlSeries) -> np.ndarray:
    n_parts = s.ranges.shape[1]
    x = np.arange(s.ranges.size, dtype=float)
    for j in range(1, len(s.operators)):
        ax.axvline(j * n_parts - 0.5, color="0.8", lw=0.8)
    ax.set_xticks([j * n_parts + (n_parts - 1) / 2 for j in range(len(s.operators))], list(s.operators))
    ax.set_xlabel("operator (parts within)")
    return x


def _limit_lines(
    ax: Any, center: float, upper: float | None, lower: float | None, names: tuple[str, str, str]
) -> None:
    ax.axhline(center, color="green", lw=1, label=f"{names[0]} {center:.4g}")
    if upper is not None:
        ax.axhline(upper, color="red", lw=1, label=f"{names[1]} {upper:.4g}")
    if lower is not None:
        ax.axhline(lower, color="red", lw=1, ls="--", label=f"{names[2]} {lower:.4g}")
    ax.legend(fontsize=7)


def _r_chart(ax: Any, s: ControlSeries) -> None:
    x = _by_operator_axis(ax, s)
    r = s.ranges.ravel()
    ax.plot(x, r, "o-", ms=3, lw=0.8)
    bad = r > s.ucl_r + 1e-12 if s.ucl_r is not None else np.zeros_like(r, dtype=bool)
    ax.plot(x[bad], r[bad], "s", color="red", ms=6)
    _limit_lines(ax, s.r_barbar, s.ucl_r, s.lcl_r if s.lcl_r else None, ("R-bar", "UCL", "LCL"))
    ax.set_title("R chart by operator")
    ax.set_ylabel("range")


def _xbar_chart(ax: Any, s: ControlSeries, unit: str) -> None:
    x = _by_operator_axis(ax, s)
    ax.plot(x, s.means.ravel(), "o-", ms=3, lw=0.8)
    _limit_lines(ax, s.xbar_barbar, s.ucl_x, s.lcl_x, ("X-barbar", "UCL", "LCL"))
    ax.set_title("X-bar chart by operator")
    ax.set_ylabel(f"mean [{unit}]" if unit else "mean")


def _part_labels_and_values(a: ParameterAnalysis) -> tuple[list[str], list[np.ndarray]]:
    d = a.data
    if isinstance(d, CrossedData):
        return list(d.parts), [d.values[i].ravel() for i in range(len(d.parts))]
    labels = [f"{op}:{p}" for j, op in enumerate(d.operators) for p in d.part_labels[j]]
    return labels, [d.values[j, i] for j in range(len(d.operators)) for i in range(d.values.shape[1])]


def _by_part(ax: Any, a: ParameterAnalysis) -> None:
    labels, groups = _part_labels_and_values(a)
    for i, g in enumerate(groups):
        ax.plot(np.full(g.size, i), g, "o", color="0.4", ms=3, alpha=0.7)
    ax.plot(range(len(groups)), [g.mean() for g in groups], "o-", color="C0", lw=1)
    ax.set_xticks(range(len(labels)), labels, rotation=45 if len(labels) > 8 else 0, fontsize=7)
    ax.set_title("Measurements by part")
    ax.set_xlabel("part")


def _by_operator(ax: Any, a: ParameterAnalysis) -> None:
    d = a.data
    if isinstance(d, CrossedData):
        groups = [d.values[:, j].ravel() for j in range(len(d.operators))]
    else:
        groups = [d.values[j].ravel() for j in range(len(d.operators))]
    ax.boxplot(groups, tick_labels=list(d.operators))
    ax.plot(range(1, len(groups) + 1), [g.mean() for g in groups], "o-", color="C1", lw=1)
    ax.set_title("Measurements by operator")
    ax.set_xlabel("operator")


def _interaction(ax: Any, a: ParameterAnalysis) -> None:
    d = a.data
    ax.set_title("Operator x part interaction")
    if not isinstance(d, CrossedData):
        ax.text(
            0.5,
            0.5,
            "not applicable:\nparts nested in operators",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        return
    cell = d.values.mean(axis=2)
    for j, op in enumerate(d.operators):
        ax.plot(range(len(d.parts)), cell[:, j], "o-", ms=3, lw=1, label=op)
    ax.set_xticks(range(len(d.parts)), list(d.parts), rotation=45 if len(d.parts) > 8 else 0, fontsize=7)
    ax.set_xlabel("part")
    ax.set_ylabel("average")
    ax.legend(fontsize=7, title="operator", title_fontsize=7)


def render_chart(a: ParameterAnalysis, path: Path, dpi: int = 80) -> None:
    """Write the six-panel chart of ``a`` to ``path`` (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 11), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2)
    unit = f" [{a.unit}]" if a.unit else ""
    fig.suptitle(f"Gauge R&R: {a.name}{unit} - {a.verdict.level.value}")
    series = control_series(a.data)
    _components(axes[0, 0], a)
    _by_part(axes[0, 1], a)
    _r_chart(axes[1, 0], series)
    _by_operator(axes[1, 1], a)
    _xbar_chart(axes[2, 0], series, a.unit)
    _interaction(axes[2, 1], a)
    fig.savefig(path, dpi=dpi, format="png")
