"""Variance components of a Gauge R&R study, their percentages and the number of distinct categories.

Each component is a linear combination of ANOVA mean squares (:class:`LinearCombination`), the
same object the confidence intervals use. Crossed design, a parts, b operators, n trials:

====================  ==========================================  ==========================
component             full model (interaction kept)               reduced model (pooled)
====================  ==========================================  ==========================
repeatability         MS_E                                        MS_pooled
part:operator         (MS_PO - MS_E) / n                          not in the model (None)
operator              (MS_O - MS_PO) / (a n)                      (MS_O - MS_pooled) / (a n)
part                  (MS_P - MS_PO) / (b n)                      (MS_P - MS_pooled) / (b n)
====================  ==========================================  ==========================

Nested (b operators, a parts per operator): repeatability MS_E, part (MS_P(O) - MS_E) / n,
operator (MS_O - MS_P(O)) / (a n). A negative estimate is set to 0 and recorded in ``notes``.
Then reproducibility = operator + part:operator, total GRR = repeatability + reproducibility,
total = total GRR + part.

Percentages: %Contribution = 100 var / var_total; %Study Var = 100 sd / sd_total (independent of
k); Study Var = k sd (k = 6 by default, 5.15 selectable); %Tolerance, two-sided, = 100 k sd / (USL
- LSL); one-sided (a single limit L) = 100 (k/2) sd / |L - mean| (that is 3 sd at k = 6, Minitab's
rule). ndc = max(1, floor(1.41 sd_part / sd_GRR)) (AIAG and Minitab use 1.41, not sqrt 2); None
when sd_GRR is 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calibtool.errors import GrrError
from calibtool.grr.anova import (
    INTERACTION,
    OPERATOR,
    PART,
    PART_IN_OPERATOR,
    REPEATABILITY,
    AnovaTable,
    CrossedAnova,
    NestedAnova,
)
from calibtool.grr.data import ZeroVariationError

COMPONENT_KEYS: tuple[str, ...] = (
    "repeatability",
    "reproducibility",
    "operator",
    "part:operator",
    "total_grr",
    "part",
    "total",
)
NDC_FACTOR = 1.41


@dataclass(frozen=True)
class MeanSquare:
    """A mean square with its degrees of freedom."""

    value: float
    df: int


@dataclass(frozen=True)
class LinearCombination:
    """``sum(coef[name] * ms[name].value)``: a variance component as a combination of mean squares."""

    coefs: dict[str, float]
    ms: dict[str, MeanSquare]

    @property
    def estimate(self) -> float:
        """The unclipped point estimate."""
        return sum(c * self.ms[k].value for k, c in self.coefs.items())

    def __add__(self, other: LinearCombination) -> LinearCombination:
        coefs = dict(self.coefs)
        for k, c in other.coefs.items():
            coefs[k] = coefs.get(k, 0.0) + c
        kept = {k: c for k, c in coefs.items() if abs(c) > 1e-15}
        return LinearCombination(kept, {**self.ms, **other.ms})


def _ms(table: AnovaTable, source: str) -> MeanSquare:
    return MeanSquare(table.ms(source), table.df(source))


def _combo(ms: dict[str, MeanSquare], **coefs: float) -> LinearCombination:
    return LinearCombination(dict(coefs), {k: ms[k] for k in coefs})


def crossed_combinations(anova: CrossedAnova) -> dict[str, LinearCombination]:
    """Linear combinations of the basic components (repeatability, operator, part:operator, part)."""
    a, b, n = anova.shape
    t = anova.model
    ms = {"P": _ms(t, PART), "O": _ms(t, OPERATOR), "E": _ms(t, REPEATABILITY)}
    combos = {"repeatability": _combo(ms, E=1.0)}
    if anova.interaction_pooled:
        combos["operator"] = _combo(ms, O=1 / (a * n), E=-1 / (a * n))
        combos["part"] = _combo(ms, P=1 / (b * n), E=-1 / (b * n))
        return combos
    ms["PO"] = _ms(t, INTERACTION)
    combos["part:operator"] = _combo(ms, PO=1 / n, E=-1 / n)
    combos["operator"] = _combo(ms, O=1 / (a * n), PO=-1 / (a * n))
    combos["part"] = _combo(ms, P=1 / (b * n), PO=-1 / (b * n))
    return combos


def nested_combinations(anova: NestedAnova) -> dict[str, LinearCombination]:
    """Linear combinations of the basic components of the nested design."""
    _, a, n = anova.shape
    t = anova.table
    ms = {"O": _ms(t, OPERATOR), "PO": _ms(t, PART_IN_OPERATOR), "E": _ms(t, REPEATABILITY)}
    return {
        "repeatability": _combo(ms, E=1.0),
        "operator": _combo(ms, O=1 / (a * n), PO=-1 / (a * n)),
        "part": _combo(ms, PO=1 / n, E=-1 / n),
    }


def derived_combinations(basic: dict[str, LinearCombination]) -> dict[str, LinearCombination]:
    """All seven components' combinations (part:operator absent when not in the model)."""
    reprod = basic["operator"] + basic["part:operator"] if "part:operator" in basic else basic["operator"]
    grr = basic["repeatability"] + reprod
    out = dict(basic)
    out.update({"reproducibility": reprod, "total_grr": grr, "total": grr + basic["part"]})
    return {k: out[k] for k in COMPONENT_KEYS if k in out}


@dataclass(frozen=True)
class VarianceComponents:
    """Variances (unit squared), negative basic estimates set to 0; ``interaction`` None if pooled."""

    repeatability: float
    operator: float
    interaction: float | None
    part: float
    notes: tuple[str, ...] = ()

    @property
    def reproducibility(self) -> float:
        """operator + part:operator."""
        return self.operator + (self.interaction or 0.0)

    @property
    def total_grr(self) -> float:
        """repeatability + reproducibility."""
        return self.repeatability + self.reproducibility

    @property
    def total(self) -> float:
        """total GRR + part."""
        return self.total_grr + self.part

    def as_dict(self) -> dict[str, float | None]:
        """The seven components by :data:`COMPONENT_KEYS`."""
        return {
            "repeatability": self.repeatability,
            "reproducibility": self.reproducibility,
            "operator": self.operator,
            "part:operator": self.interaction,
            "total_grr": self.total_grr,
            "part": self.part,
            "total": self.total,
        }


def variance_components(basic: dict[str, LinearCombination]) -> VarianceComponents:
    """Point estimates of the basic combinations, negative ones set to 0 with a note."""
    values: dict[str, float] = {}
    notes: list[str] = []
    for key, combo in basic.items():
        est = combo.estimate
        if est < 0.0:
            notes.append(f"{key} variance estimate {est:.4g} is negative; set to 0")
            est = 0.0
        values[key] = est
    return VarianceComponents(
        repeatability=values["repeatability"],
        operator=values["operator"],
        interaction=values.get("part:operator"),
        part=values["part"],
        notes=tuple(notes),
    )


@dataclass(frozen=True)
class Tolerance:
    """A two-sided tolerance ``width`` (USL - LSL) or a one-sided specification ``limit``."""

    width: float | None = None
    limit: float | None = None

    def __post_init__(self) -> None:
        if (self.width is None) == (self.limit is None):
            raise GrrError("a tolerance is either a width (USL - LSL) or one limit; got both or neither")
        if self.width is not None and not (math.isfinite(self.width) and self.width > 0):
            raise GrrError(f"tolerance width must be a positive number, got {self.width}; pass USL - LSL")
        if self.limit is not None and not math.isfinite(self.limit):
            raise GrrError(f"one-sided tolerance limit must be finite, got {self.limit}")

    def scaled(self, factor: float) -> Tolerance:
        """The same tolerance in a unit ``factor`` times smaller (e.g. 1000 for m -> mm)."""
        if self.width is not None:
            return Tolerance(width=self.width * factor)
        return Tolerance(limit=(self.limit or 0.0) * factor)

    def to_dict(self) -> dict[str, float | str | None]:
        """Plain data for grr.json."""
        kind = "two_sided" if self.width is not None else "one_sided"
        return {"kind": kind, "width": self.width, "limit": self.limit}


@dataclass(frozen=True)
class ComponentTable:
    """Per component: variance, sd, k sd and the percentages; ``pct_tolerance`` None without tolerance."""

    variance: dict[str, float | None]
    std_dev: dict[str, float | None]
    study_var: dict[str, float | None]
    pct_contribution: dict[str, float | None]
    pct_study_var: dict[str, float | None]
    pct_tolerance: dict[str, float | None] | None
    ndc: int | None
    ndc_raw: float | None


def ndc(sd_part: float, sd_grr: float) -> tuple[int | None, float | None]:
    """(max(1, floor(1.41 sd_part / sd_grr)), the unrounded ratio); (None, None) when sd_grr is 0."""
    if sd_grr <= 0.0:
        return None, None
    raw = NDC_FACTOR * sd_part / sd_grr
    return max(1, math.floor(raw)), raw


def _tolerance_denominator(tolerance: Tolerance, k: float, mean: float) -> tuple[float, float]:
    if tolerance.width is not None:
        return k, tolerance.width
    distance = abs((tolerance.limit or 0.0) - mean)
    if distance == 0.0:
        raise GrrError(
            f"one-sided tolerance limit {tolerance.limit} equals the study mean; %Tolerance is undefined; "
            "give the specification limit, not a nominal value"
        )
    return k / 2.0, distance


def component_table(
    vc: VarianceComponents, k: float, tolerance: Tolerance | None, mean: float
) -> ComponentTable:
    """Percentages, Study Var and ndc of ``vc``; ``mean`` is the study mean (one-sided tolerance)."""
    var = vc.as_dict()
    if not vc.total > 0.0:
        raise ZeroVariationError("the total variance is 0; a Gauge R&R needs variation to decompose")
    total_var, total_sd = vc.total, math.sqrt(vc.total)
    sd = {c: None if v is None else math.sqrt(v) for c, v in var.items()}
    pct_tol = None
    if tolerance is not None:
        mult, denom = _tolerance_denominator(tolerance, k, mean)
        pct_tol = {c: None if s is None else 100.0 * mult * s / denom for c, s in sd.items()}
    n, raw = ndc(sd["part"] or 0.0, sd["total_grr"] or 0.0)
    return ComponentTable(
        variance=var,
        std_dev=sd,
        study_var={c: None if s is None else k * s for c, s in sd.items()},
        pct_contribution={c: None if v is None else 100.0 * v / total_var for c, v in var.items()},
        pct_study_var={c: None if s is None else 100.0 * s / total_sd for c, s in sd.items()},
        pct_tolerance=pct_tol,
        ndc=n,
        ndc_raw=raw,
    )
