"""Confidence intervals on variance components (two-sided, ``level`` = 0.90 by default as in AIAG).

Default method ``mls``, the modified large-sample intervals of Burdick & Graybill (1992),
*Confidence Intervals on Variance Components*, as used by AIAG MSA and Burdick, Borror & Montgomery
(2005). For a combination ``theta = sum c_q S_q`` of mean squares S_q (df n_q), with each tail
alpha = (1 - level) / 2, ``G_q = 1 - n_q / chi2_{1-alpha, n_q}`` and ``H_q = n_q / chi2_{alpha, n_q} - 1``:

* all coefficients positive (repeatability, total GRR, total) -- Graybill & Wang:
  ``L = theta - sqrt(sum G_q^2 c_q^2 S_q^2)``, ``U = theta + sqrt(sum H_q^2 c_q^2 S_q^2)``;
  a single mean square gives the exact chi-square interval;
* positive and negative coefficients (part, operator, part:operator, and reproducibility in the full
  model) -- Ting, Burdick, Graybill, Jeyaratnam & Lu (1990), with the cross terms ``G_qr``, ``H_qr``
  from F quantiles and the ``G*`` / ``H*`` terms between pairs of same-sign mean squares.

A negative lower limit is set to 0. Standard-deviation limits are the square roots.

Method ``satterthwaite``: ``nu = theta^2 / sum (c_q S_q)^2 / n_q``,
``[nu theta / chi2_{1-alpha, nu}, nu theta / chi2_{alpha, nu}]``; undefined (None) when theta <= 0.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from scipy import stats

from calibtool.grr.components import LinearCombination

_Term = tuple[float, float, int]  # (|coefficient|, mean square, df)


class CiMethod(str, enum.Enum):
    """Closed set of interval methods."""

    MLS = "mls"
    SATTERTHWAITE = "satterthwaite"


@dataclass(frozen=True)
class Interval:
    """Limits on a variance (unit squared); None where undefined."""

    var_lo: float | None
    var_hi: float | None

    @property
    def sd_lo(self) -> float | None:
        """Lower limit on the standard deviation."""
        return None if self.var_lo is None else math.sqrt(self.var_lo)

    @property
    def sd_hi(self) -> float | None:
        """Upper limit on the standard deviation."""
        return None if self.var_hi is None else math.sqrt(self.var_hi)

    def to_dict(self) -> dict[str, list[float | None]]:
        """``{"var": [lo, hi], "sd": [lo, hi]}``."""
        return {"var": [self.var_lo, self.var_hi], "sd": [self.sd_lo, self.sd_hi]}


def _g(df: int, alpha: float) -> float:
    return 1.0 - df / float(stats.chi2.ppf(1.0 - alpha, df))


def _h(df: int, alpha: float) -> float:
    return df / float(stats.chi2.ppf(alpha, df)) - 1.0


def _g_cross(n_q: int, n_r: int, alpha: float) -> float:
    f = float(stats.f.ppf(1.0 - alpha, n_q, n_r))
    return ((f - 1.0) ** 2 - _g(n_q, alpha) ** 2 * f**2 - _h(n_r, alpha) ** 2) / f


def _h_cross(n_q: int, n_r: int, alpha: float) -> float:
    f = float(stats.f.ppf(alpha, n_q, n_r))
    return ((1.0 - f) ** 2 - _h(n_q, alpha) ** 2 * f**2 - _g(n_r, alpha) ** 2) / f


def _star(n_q: int, n_t: int, coef: float, alpha: float, lower: bool) -> float:
    """G*_qt (lower=True, alpha upper tail) or H*_qt; ``coef`` is 1 / (number of same-sign terms - 1)."""
    n = n_q + n_t
    if lower:
        first = (1.0 - n / float(stats.chi2.ppf(1.0 - alpha, n))) ** 2
        g_q, g_t = _g(n_q, alpha), _g(n_t, alpha)
    else:
        first = (n / float(stats.chi2.ppf(alpha, n)) - 1.0) ** 2
        g_q, g_t = _h(n_q, alpha), _h(n_t, alpha)
    return coef * (first * n**2 / (n_q * n_t) - g_q**2 * n_q / n_t - g_t**2 * n_t / n_q)


def _pair_sum(terms: list[_Term], alpha: float, lower: bool) -> float:
    if len(terms) < 2:
        return 0.0
    coef = 1.0 / (len(terms) - 1)
    total = 0.0
    for i, (c_i, s_i, n_i) in enumerate(terms):
        for c_t, s_t, n_t in terms[i + 1 :]:
            total += _star(n_i, n_t, coef, alpha, lower) * c_i * c_t * s_i * s_t
    return total


def _split(combo: LinearCombination) -> tuple[list[_Term], list[_Term]]:
    pos = [(c, combo.ms[k].value, combo.ms[k].df) for k, c in combo.coefs.items() if c > 0]
    neg = [(-c, combo.ms[k].value, combo.ms[k].df) for k, c in combo.coefs.items() if c < 0]
    return pos, neg


def mls_interval(combo: LinearCombination, level: float) -> Interval:
    """Modified large-sample interval on ``combo`` (see module doc)."""
    alpha = (1.0 - level) / 2.0
    theta = combo.estimate
    pos, neg = _split(combo)
    v_lo = sum((_g(n, alpha) * c * s) ** 2 for c, s, n in pos) + sum(
        (_h(n, alpha) * c * s) ** 2 for c, s, n in neg
    )
    v_hi = sum((_h(n, alpha) * c * s) ** 2 for c, s, n in pos) + sum(
        (_g(n, alpha) * c * s) ** 2 for c, s, n in neg
    )
    if neg:
        for c_q, s_q, n_q in pos:
            for c_r, s_r, n_r in neg:
                v_lo += _g_cross(n_q, n_r, alpha) * c_q * c_r * s_q * s_r
                v_hi += _h_cross(n_q, n_r, alpha) * c_q * c_r * s_q * s_r
        v_lo += _pair_sum(pos, alpha, lower=True)
        v_hi += _pair_sum(neg, alpha, lower=False)
    lo = theta - math.sqrt(max(v_lo, 0.0))
    hi = theta + math.sqrt(max(v_hi, 0.0))
    return Interval(var_lo=max(lo, 0.0), var_hi=max(hi, 0.0))


def satterthwaite_interval(combo: LinearCombination, level: float) -> Interval:
    """Satterthwaite interval on ``combo``; limits None when the estimate is not positive."""
    alpha = (1.0 - level) / 2.0
    theta = combo.estimate
    denom = sum((c * combo.ms[k].value) ** 2 / combo.ms[k].df for k, c in combo.coefs.items())
    if theta <= 0.0 or denom <= 0.0:
        return Interval(None, None)
    nu = theta**2 / denom
    return Interval(
        var_lo=nu * theta / float(stats.chi2.ppf(1.0 - alpha, nu)),
        var_hi=nu * theta / float(stats.chi2.ppf(alpha, nu)),
    )


def component_intervals(
    combos: dict[str, LinearCombination], method: CiMethod, level: float
) -> dict[str, Interval]:
    """Intervals on every component combination with ``method`` at two-sided ``level``."""
    fn = mls_interval if method is CiMethod.MLS else satterthwaite_interval
    return {key: fn(combo, level) for key, combo in combos.items()}
