"""The Average-and-Range method (AIAG MSA 4th ed.), independent of the ANOVA code path.

For a crossed study of n parts, m operators and r trials, in sigma units (no 5.15 / 6 multiplier):

* ``R_bar[j]``: mean over parts of the range of operator j's trials; ``R_barbar`` their mean;
  ``Xbar[j]``: operator j's mean; ``X_diff = max Xbar - min Xbar``; ``R_p`` the range of part means;
* ``EV = R_barbar K1``, ``AV = sqrt((X_diff K2)^2 - EV^2 / (n r))`` (0 when negative under the root),
  ``GRR = sqrt(EV^2 + AV^2)``, ``PV = R_p K3``, ``TV = sqrt(GRR^2 + PV^2)``;
* ``%EV = 100 EV / TV`` (likewise %AV, %GRR, %PV), ``ndc = max(1, floor(1.41 PV / GRR))``;
* range chart: ``UCL_R = D4 R_barbar``, ``LCL_R = D3 R_barbar``; X-bar chart ``Xbarbar +- A2 R_barbar``.

K1, K2, K3, D3, D4 and A2 come from :mod:`calibtool.grr.constants`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import GrrError
from calibtool.grr import constants
from calibtool.grr.components import NDC_FACTOR
from calibtool.grr.data import CrossedData, GrrData

RANGE_TOLERANCE = 1e-12


@dataclass(frozen=True)
class OutOfControl:
    """A part x operator range beyond the range-chart limits."""

    operator: str
    part: str
    range: float
    limit: str  # "UCL_R" or "LCL_R"


@dataclass(frozen=True)
class ControlSeries:
    """Range and mean per operator and part, for the R and X-bar charts.

    ranges, means: (n_operators, n_parts_per_operator); ``part_labels[j]`` label operator j's row.
    Limits are None when the number of trials is beyond the tabulated chart constants.
    """

    operators: tuple[str, ...]
    part_labels: tuple[tuple[str, ...], ...]
    ranges: NDArray[np.float64]
    means: NDArray[np.float64]
    r_barbar: float
    ucl_r: float | None
    lcl_r: float | None
    xbar_barbar: float
    ucl_x: float | None
    lcl_x: float | None
    out_of_control: tuple[OutOfControl, ...]


def _by_operator(data: GrrData) -> tuple[NDArray[np.float64], tuple[tuple[str, ...], ...]]:
    if isinstance(data, CrossedData):
        return np.transpose(data.values, (1, 0, 2)), tuple(data.parts for _ in data.operators)
    return data.values, data.part_labels


def _out_of_control(
    ranges: NDArray[np.float64],
    ops: tuple[str, ...],
    labels: tuple[tuple[str, ...], ...],
    ucl: float | None,
    lcl: float | None,
) -> tuple[OutOfControl, ...]:
    found = []
    for j, op in enumerate(ops):
        for i, part in enumerate(labels[j]):
            r = float(ranges[j, i])
            if ucl is not None and r > ucl + RANGE_TOLERANCE:
                found.append(OutOfControl(op, part, r, "UCL_R"))
            elif lcl is not None and lcl > 0 and r < lcl - RANGE_TOLERANCE:
                found.append(OutOfControl(op, part, r, "LCL_R"))
    return tuple(found)


def control_series(data: GrrData) -> ControlSeries:
    """Ranges, means and chart limits by operator (both designs)."""
    values, labels = _by_operator(data)
    ranges = np.ptp(values, axis=2)
    means = values.mean(axis=2)
    r_bb = float(ranges.mean())
    x_bb = float(values.mean())
    n = data.n_trials
    d3, d4, a2 = constants.D3.get(n), constants.D4.get(n), constants.A2.get(n)
    ucl_r = None if d4 is None else d4 * r_bb
    lcl_r = None if d3 is None else d3 * r_bb
    return ControlSeries(
        operators=data.operators,
        part_labels=labels,
        ranges=ranges,
        means=means,
        r_barbar=r_bb,
        ucl_r=ucl_r,
        lcl_r=lcl_r,
        xbar_barbar=x_bb,
        ucl_x=None if a2 is None else x_bb + a2 * r_bb,
        lcl_x=None if a2 is None else x_bb - a2 * r_bb,
        out_of_control=_out_of_control(ranges, data.operators, labels, ucl_r, lcl_r),
    )


@dataclass(frozen=True)
class AverageRange:
    """Average-and-Range results in sigma units (the parameter's unit); percentages of TV."""

    r_bar: dict[str, float]
    xbar: dict[str, float]
    r_barbar: float
    x_diff: float
    r_p: float
    k1: float
    k2: float
    k3: float
    ev: float
    av: float
    grr: float
    pv: float
    tv: float
    pct_ev: float | None
    pct_av: float | None
    pct_grr: float | None
    pct_pv: float | None
    ndc: int | None
    ndc_raw: float | None
    ucl_r: float | None
    lcl_r: float | None
    out_of_control: tuple[OutOfControl, ...]
    notes: tuple[str, ...] = ()


def unsupported_reason(data: GrrData) -> str | None:
    """Why the Average-and-Range method cannot be applied to ``data``, or None when it can."""
    if not isinstance(data, CrossedData):
        return "the Average-and-Range method needs a crossed design; the study is nested"
    n_parts, n_ops, n_trials = data.values.shape
    top = constants.MAX_TABULATED
    if max(n_parts, n_ops, n_trials) > top:
        return f"Average-and-Range constants are tabulated for 2 to {top} parts, operators and trials"
    return None


def average_and_range(data: GrrData) -> AverageRange:
    """AIAG Average-and-Range analysis; raises :class:`GrrError` when :func:`unsupported_reason` says so."""
    reason = unsupported_reason(data)
    if reason is not None or not isinstance(data, CrossedData):
        raise GrrError(f"{reason}; use the ANOVA results")
    n_parts, n_ops, n_trials = data.values.shape
    k1, k2, k3 = constants.k1(n_trials), constants.k2(n_ops), constants.k3(n_parts)
    if k1 is None or k2 is None or k3 is None:
        raise GrrError("Average-and-Range constants missing for this study size; use the ANOVA results")
    series = control_series(data)
    xbar = data.values.mean(axis=(0, 2))
    r_p = float(np.ptp(data.values.mean(axis=(1, 2))))
    x_diff = float(np.ptp(xbar))
    ev = series.r_barbar * k1
    under = (x_diff * k2) ** 2 - ev**2 / (n_parts * n_trials)
    notes: tuple[str, ...] = ()
    if under < 0:
        notes += (f"AV: {under:.4g} under the root is negative; AV set to 0",)
    av = math.sqrt(max(under, 0.0))
    grr = math.hypot(ev, av)
    pv = r_p * k3
    tv = math.hypot(grr, pv)
    ndc = None if grr == 0 else max(1, math.floor(NDC_FACTOR * pv / grr))
    if tv == 0:
        notes += ("TV is 0 (the values vary only through the part x operator interaction)",)

    def pct(x: float) -> float | None:
        return None if tv == 0 else 100 * x / tv

    return AverageRange(
        r_bar=dict(zip(data.operators, series.ranges.mean(axis=1).tolist(), strict=True)),
        xbar=dict(zip(data.operators, xbar.tolist(), strict=True)),
        r_barbar=series.r_barbar,
        x_diff=x_diff,
        r_p=r_p,
        k1=k1,
        k2=k2,
        k3=k3,
        ev=ev,
        av=av,
        grr=grr,
        pv=pv,
        tv=tv,
        pct_ev=pct(ev),
        pct_av=pct(av),
        pct_grr=pct(grr),
        pct_pv=pct(pv),
        ndc=ndc,
        ndc_raw=None if grr == 0 else NDC_FACTOR * pv / grr,
        ucl_r=series.ucl_r,
        lcl_r=series.lcl_r,
        out_of_control=series.out_of_control,
        notes=notes,
    )
