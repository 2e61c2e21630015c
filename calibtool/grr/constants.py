"""Tabulated constants of the Average-and-Range method and of range control charts.

* ``D2_STAR_G1[m]``: AIAG MSA (4th ed.) Appendix C ``d2*`` for one subgroup (g = 1) of size m, which
  equals ``sqrt(E[R^2])`` for the range R of m standard normal values (rechecked here by numerical
  integration to 5 decimals; m = 15 is 3.55323).
* ``D2[m]``: the control-chart ``d2 = E[R]`` (the ``d2*`` limit for many subgroups).
* AIAG ``K1`` (by number of trials) = 1 / d2, ``K2`` (by number of operators) and ``K3`` (by number
  of parts) = 1 / d2*(g = 1), as printed to four decimals in the manual (K1 0.8862 / 0.5908, K2
  0.7071 / 0.5231, K3 0.7071 ... 0.3146 for 2 ... 10 parts). Counts beyond the printed tables use the
  same formula, rounded to four decimals like the manual.
* Range-chart constants ``D3``, ``D4`` and the X-bar chart ``A2`` (ASTM / AIAG) for subgroup sizes
  2 to 10 (the number of trials).
"""

from __future__ import annotations

D2: dict[int, float] = {
    2: 1.12838,
    3: 1.69257,
    4: 2.05875,
    5: 2.32593,
    6: 2.53441,
    7: 2.70436,
    8: 2.84720,
    9: 2.97003,
    10: 3.07751,
    11: 3.17287,
    12: 3.25846,
    13: 3.33598,
    14: 3.40676,
    15: 3.47183,
    16: 3.53198,
    17: 3.58788,
    18: 3.64006,
    19: 3.68896,
    20: 3.73495,
}

D2_STAR_G1: dict[int, float] = {
    2: 1.41421,
    3: 1.91155,
    4: 2.23887,
    5: 2.48124,
    6: 2.67253,
    7: 2.82981,
    8: 2.96288,
    9: 3.07794,
    10: 3.17905,
    11: 3.26909,
    12: 3.35016,
    13: 3.42378,
    14: 3.49116,
    15: 3.55323,
    16: 3.61071,
    17: 3.66422,
    18: 3.71424,
    19: 3.76118,
    20: 3.80537,
}

AIAG_K1: dict[int, float] = {2: 0.8862, 3: 0.5908}
AIAG_K2: dict[int, float] = {2: 0.7071, 3: 0.5231}
AIAG_K3: dict[int, float] = {
    2: 0.7071,
    3: 0.5231,
    4: 0.4467,
    5: 0.4030,
    6: 0.3742,
    7: 0.3534,
    8: 0.3375,
    9: 0.3249,
    10: 0.3146,
}

A2: dict[int, float] = {
    2: 1.880,
    3: 1.023,
    4: 0.729,
    5: 0.577,
    6: 0.483,
    7: 0.419,
    8: 0.373,
    9: 0.337,
    10: 0.308,
}
D3: dict[int, float] = {2: 0.0, 3: 0.0, 4: 0.0, 5: 0.0, 6: 0.0, 7: 0.076, 8: 0.136, 9: 0.184, 10: 0.223}
D4: dict[int, float] = {
    2: 3.267,
    3: 2.574,
    4: 2.282,
    5: 2.114,
    6: 2.004,
    7: 1.924,
    8: 1.864,
    9: 1.816,
    10: 1.777,
}

MAX_TABULATED = max(D2_STAR_G1)
MAX_CHART_SUBGROUP = max(D4)


def k1(n_trials: int) -> float | None:
    """AIAG K1 for ``n_trials`` trials (1 / d2), or None beyond the table."""
    if n_trials in AIAG_K1:
        return AIAG_K1[n_trials]
    return round(1.0 / D2[n_trials], 4) if n_trials in D2 else None


def k2(n_operators: int) -> float | None:
    """AIAG K2 for ``n_operators`` operators (1 / d2*, g = 1), or None beyond the table."""
    if n_operators in AIAG_K2:
        return AIAG_K2[n_operators]
    return round(1.0 / D2_STAR_G1[n_operators], 4) if n_operators in D2_STAR_G1 else None


def k3(n_parts: int) -> float | None:
    """AIAG K3 for ``n_parts`` parts (1 / d2*, g = 1), or None beyond the table."""
    if n_parts in AIAG_K3:
        return AIAG_K3[n_parts]
    return round(1.0 / D2_STAR_G1[n_parts], 4) if n_parts in D2_STAR_G1 else None
