"""The Gauge R&R analysis of one parameter: ANOVA, components, intervals, Average-and-Range, verdict.

:func:`analyze` runs both independent code paths (ANOVA and, for crossed designs, Average-and-Range)
on one :class:`~calibtool.grr.data.CrossedData` or :class:`~calibtool.grr.data.NestedData` and
returns a :class:`ParameterAnalysis` that renders itself to plain data (``to_dict``) for grr.json.
Conventions are those of :class:`GrrSettings` (Minitab's by default) and are written into the report.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from calibtool.errors import GrrError
from calibtool.grr import components as comp
from calibtool.grr.anova import CrossedAnova, NestedAnova, crossed_anova, nested_anova
from calibtool.grr.bias import BiasStats, bias_by_operator
from calibtool.grr.ci import CiMethod, Interval, component_intervals
from calibtool.grr.data import CrossedData, Design, GrrData
from calibtool.grr.serialize import analysis_to_dict
from calibtool.grr.verdict import Verdict, judge
from calibtool.grr.xbar_r import AverageRange, average_and_range, unsupported_reason

CI_NAMES = {
    CiMethod.MLS: "MLS (modified large-sample, Burdick & Graybill 1992; Ting et al. 1990 for differences)",
    CiMethod.SATTERTHWAITE: "Satterthwaite approximate degrees of freedom",
}


@dataclass(frozen=True)
class GrrSettings:
    """Study-wide conventions; invalid values raise :class:`GrrError`."""

    alpha: float = 0.05
    keep_interaction: bool = False
    k: float = 6.0
    ci_method: CiMethod = CiMethod.MLS
    ci_level: float = 0.90
    design: Design = Design.AUTO

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 1.0:
            raise GrrError(f"alpha must lie in (0, 1), got {self.alpha}; the usual value is 0.05")
        if not (math.isfinite(self.k) and self.k > 0):
            raise GrrError(f"study-variation multiplier k must be positive, got {self.k}; use 6 or 5.15")
        if not 0.0 < self.ci_level < 1.0:
            raise GrrError(f"ci_level must lie in (0, 1), got {self.ci_level}; the AIAG value is 0.90")

    def conventions(self) -> dict[str, str]:
        """The conventions that change the numbers, in words."""
        pool = (
            "never (keep_interaction)"
            if self.keep_interaction
            else f"pooled into repeatability when p >= {self.alpha:g} (Minitab)"
        )
        return {
            "anova_f_tests": "full model: part and operator vs MS part:operator, part:operator vs MS "
            "repeatability; reduced model: part and operator vs pooled MS repeatability (Minitab)",
            "interaction": pool,
            "negative_components": "set to 0 and noted",
            "study_var": f"k = {self.k:g} standard deviations",
            "pct_tolerance": "two-sided 100 k sd / (USL - LSL); one-sided 100 (k/2) sd / |limit - mean|",
            "ndc": "max(1, floor(1.41 sd_part / sd_GRR))",
            "ci": f"two-sided {100 * self.ci_level:g} % intervals on the variance components, "
            + CI_NAMES[self.ci_method],
            "verdict": "total GRR %Tolerance if a tolerance is given else %Study Var: < 10 % acceptable, "
            "10-30 % conditional, > 30 % unacceptable; ndc >= 5 required",
            "xbar_r": "AIAG Average-and-Range, K1 by trials, K2 by operators, K3 by parts, sigma units",
        }

    def to_dict(self) -> dict[str, object]:
        """Plain data for grr.json."""
        return {
            "alpha": self.alpha,
            "keep_interaction": self.keep_interaction,
            "k": self.k,
            "ci_method": self.ci_method.value,
            "ci_level": self.ci_level,
            "design": self.design.value,
            "conventions": self.conventions(),
        }


@dataclass(frozen=True)
class ParameterAnalysis:
    """Everything computed for one parameter, in its ``unit`` (percentages are unit-free)."""

    data: GrrData
    settings: GrrSettings
    anova: CrossedAnova | NestedAnova
    components: comp.VarianceComponents
    table: comp.ComponentTable
    ci: dict[str, Interval]
    xbar_r: AverageRange | None
    verdict: Verdict
    tolerance: comp.Tolerance | None
    bias: tuple[BiasStats, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def name(self) -> str:
        """Parameter name, e.g. ``lidar.yaw`` or ``value``."""
        return self.data.name

    @property
    def unit(self) -> str:
        """Unit of values, components' standard deviations and Study Var."""
        return self.data.unit

    def to_dict(self) -> dict[str, object]:
        """Plain data for grr.json (layout in :mod:`calibtool.grr.serialize`)."""
        return analysis_to_dict(self)


def _anova(data: GrrData, settings: GrrSettings) -> tuple[CrossedAnova | NestedAnova, dict]:
    if isinstance(data, CrossedData):
        anova = crossed_anova(data, settings.alpha, settings.keep_interaction)
        return anova, comp.crossed_combinations(anova)
    nested = nested_anova(data)
    return nested, comp.nested_combinations(nested)


def _xbar_r(data: GrrData) -> tuple[AverageRange | None, tuple[str, ...]]:
    reason = unsupported_reason(data)
    if reason is not None:
        return None, (f"Average-and-Range not computed: {reason}",)
    result = average_and_range(data)
    return result, result.notes


def analyze(
    data: GrrData,
    settings: GrrSettings | None = None,
    tolerance: comp.Tolerance | None = None,
    truth_by_part: Mapping[str, float] | None = None,
) -> ParameterAnalysis:
    """Full Gauge R&R analysis of one parameter (see the module doc)."""
    settings = settings or GrrSettings()
    anova, basic = _anova(data, settings)
    vc = comp.variance_components(basic)
    table = comp.component_table(vc, settings.k, tolerance, float(data.values.mean()))
    ci = component_intervals(comp.derived_combinations(basic), settings.ci_method, settings.ci_level)
    xr, xr_notes = _xbar_r(data)
    pct_tol = None if table.pct_tolerance is None else table.pct_tolerance["total_grr"]
    verdict = judge(table.pct_study_var["total_grr"] or 0.0, pct_tol, table.ndc)
    bias = bias_by_operator(data, truth_by_part) if truth_by_part else ()
    notes = vc.notes + xr_notes
    if isinstance(anova, CrossedAnova) and anova.interaction_pooled:
        notes += (_pooled_note(anova.full.rows["part:operator"].p, settings.alpha),)
    return ParameterAnalysis(
        data=data,
        settings=settings,
        anova=anova,
        components=vc,
        table=table,
        ci=ci,
        xbar_r=xr,
        verdict=verdict,
        tolerance=tolerance,
        bias=bias,
        notes=notes,
    )


def _pooled_note(p: float | None, alpha: float) -> str:
    why = "its F ratio is 0 / 0" if p is None else f"p = {p:.3g} >= {alpha:g}"
    return f"part:operator interaction pooled into repeatability ({why})"
