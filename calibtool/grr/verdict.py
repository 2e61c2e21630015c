"""AIAG acceptance of a measurement system from its total GRR percentage and its ndc.

The percentage judged is total GRR %Tolerance when a tolerance is given, else total GRR %Study
Var: below 10 % acceptable, 10 % to 30 % (inclusive) conditionally acceptable, above 30 %
unacceptable. Independently ndc must be at least 5: a smaller ndc makes the verdict unacceptable.
The verdict keeps its reasons.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

ACCEPTABLE_BELOW_PCT = 10.0
CONDITIONAL_UP_TO_PCT = 30.0
MIN_NDC = 5


class VerdictLevel(str, enum.Enum):
    """Closed set of AIAG verdicts, best first."""

    ACCEPTABLE = "acceptable"
    CONDITIONAL = "conditional"
    UNACCEPTABLE = "unacceptable"


_ORDER = (VerdictLevel.ACCEPTABLE, VerdictLevel.CONDITIONAL, VerdictLevel.UNACCEPTABLE)


@dataclass(frozen=True)
class Verdict:
    """The level, the percentage it was judged on (``metric``, ``value``), ndc, and why."""

    level: VerdictLevel
    metric: str
    value: float
    ndc: int | None
    reasons: tuple[str, ...]

    def to_dict(self) -> dict[str, object]:
        """Plain data for grr.json."""
        return {
            "level": self.level.value,
            "metric": self.metric,
            "value": self.value,
            "ndc": self.ndc,
            "reasons": list(self.reasons),
        }


def _level_of_pct(pct: float) -> VerdictLevel:
    if pct < ACCEPTABLE_BELOW_PCT:
        return VerdictLevel.ACCEPTABLE
    if pct <= CONDITIONAL_UP_TO_PCT:
        return VerdictLevel.CONDITIONAL
    return VerdictLevel.UNACCEPTABLE


def judge(pct_study_var_grr: float, pct_tolerance_grr: float | None, ndc: int | None) -> Verdict:
    """AIAG verdict; ``ndc`` None means sd_GRR is 0 (unbounded discrimination)."""
    if pct_tolerance_grr is not None:
        metric, value = "pct_tolerance", pct_tolerance_grr
        label = "%Tolerance"
    else:
        metric, value = "pct_study_var", pct_study_var_grr
        label = "%Study Var"
    level = _level_of_pct(value)
    reasons = [f"total GRR {label} {value:.2f} % is {level.value} (< 10 % acceptable, <= 30 % conditional)"]
    if ndc is not None and ndc < MIN_NDC:
        reasons.append(f"ndc {ndc} < {MIN_NDC}: the gauge cannot tell the parts apart well enough")
        level = VerdictLevel.UNACCEPTABLE
    elif ndc is None:
        reasons.append("ndc unbounded: no gauge variation was measured")
    return Verdict(level=level, metric=metric, value=value, ndc=ndc, reasons=tuple(reasons))


def worst(levels: list[VerdictLevel]) -> VerdictLevel | None:
    """The worst of ``levels`` (None for an empty list)."""
    return max(levels, key=_ORDER.index) if levels else None
