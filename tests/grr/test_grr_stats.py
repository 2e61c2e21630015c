"""Statistics beyond the published examples: nested design, full model, intervals, constants, verdicts."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from calibtool.grr import constants
from calibtool.grr.analysis import GrrSettings, analyze
from calibtool.grr.anova import crossed_anova, nested_anova
from calibtool.grr.ci import CiMethod, mls_interval, satterthwaite_interval
from calibtool.grr.components import (
    LinearCombination,
    MeanSquare,
    Tolerance,
    crossed_combinations,
    ndc,
    nested_combinations,
)
from calibtool.grr.data import CrossedData, Design, Measurement, NestedData, build_data
from calibtool.grr.verdict import VerdictLevel, judge
from calibtool.grr.xbar_r import average_and_range


def _crossed(values: np.ndarray) -> CrossedData:
    a, b, _ = values.shape
    return CrossedData("v", "", tuple(map(str, range(a))), tuple("ABCDEFG"[:b]), values)


def _simulate_crossed(
    rng: np.random.Generator, shape: tuple[int, int, int], sd: dict[str, float]
) -> np.ndarray:
    a, b, n = shape
    return (
        rng.normal(0, sd["part"], (a, 1, 1))
        + rng.normal(0, sd["operator"], (1, b, 1))
        + rng.normal(0, sd["part:operator"], (a, b, 1))
        + rng.normal(0, sd["repeatability"], (a, b, n))
    )


def test_crossed_full_model_estimators_are_unbiased() -> None:
    rng = np.random.default_rng(7)
    sd = {"part": 1.0, "operator": 0.4, "part:operator": 0.3, "repeatability": 0.2}
    est: dict[str, list[float]] = {k: [] for k in sd}
    for _ in range(400):
        combos = crossed_combinations(
            crossed_anova(_crossed(_simulate_crossed(rng, (6, 4, 3), sd)), keep_interaction=True)
        )
        for k in sd:
            est[k].append(combos[k].estimate)
    for k, s in sd.items():
        values = np.asarray(est[k])
        assert abs(values.mean() - s**2) < 4 * values.std() / math.sqrt(values.size), k


def test_nested_sums_equal_crossed_part_plus_interaction() -> None:
    values = np.random.default_rng(3).normal(size=(5, 3, 2))  # parts x operators x trials
    crossed = crossed_anova(_crossed(values), keep_interaction=True).full.rows
    nested_data = NestedData(
        "v",
        "",
        ("A", "B", "C"),
        tuple(tuple(map(str, range(5))) for _ in range(3)),
        np.transpose(values, (1, 0, 2)),
    )
    nested = nested_anova(nested_data).table.rows
    assert nested["operator"].ss == pytest.approx(crossed["operator"].ss)
    assert nested["part(operator)"].ss == pytest.approx(crossed["part"].ss + crossed["part:operator"].ss)
    assert nested["part(operator)"].df == crossed["part"].df + crossed["part:operator"].df
    assert nested["repeatability"].ss == pytest.approx(crossed["repeatability"].ss)
    assert nested["operator"].f == pytest.approx(nested["operator"].ms / nested["part(operator)"].ms)


def test_nested_estimators_are_unbiased() -> None:
    rng = np.random.default_rng(11)
    b, a, n, sd_o, sd_p, sd_e = 4, 5, 3, 0.5, 1.0, 0.25
    est: dict[str, list[float]] = {"operator": [], "part": [], "repeatability": []}
    for _ in range(400):
        v = rng.normal(0, sd_o, (b, 1, 1)) + rng.normal(0, sd_p, (b, a, 1)) + rng.normal(0, sd_e, (b, a, n))
        data = NestedData(
            "v", "", tuple("ABCD"), tuple(tuple(f"{o}{i}" for i in range(a)) for o in "ABCD"), v
        )
        for k, c in nested_combinations(nested_anova(data)).items():
            est[k].append(c.estimate)
    for k, s in {"operator": sd_o, "part": sd_p, "repeatability": sd_e}.items():
        values = np.asarray(est[k])
        assert abs(values.mean() - s**2) < 4 * values.std() / math.sqrt(values.size), k


def test_auto_design_detects_nested_parts_and_skips_average_and_range() -> None:
    rng = np.random.default_rng(5)
    rows = [
        Measurement(f"{o}{p}", o, str(t), float(p + rng.normal(0, 0.1)))
        for o in "AB"
        for p in range(3)
        for t in range(2)
    ]
    data = build_data(rows)
    assert isinstance(data, NestedData) and data.part_labels == (("A0", "A1", "A2"), ("B0", "B1", "B2"))
    result = analyze(data)
    assert result.xbar_r is None and any("needs a crossed design" in n for n in result.notes)
    assert result.to_dict()["anova"]["design"] == "nested"
    assert result.table.variance["part:operator"] is None
    reused = [Measurement(r.part[1], r.operator, r.trial, r.value) for r in rows]
    assert isinstance(build_data(reused), CrossedData)
    assert build_data(reused, design=Design.NESTED).values == pytest.approx(data.values)


def test_full_model_components_clip_negative_interaction(
    aiag: tuple[Path, dict[str, Any]], aiag_data: CrossedData
) -> None:
    ms = {k: v["MS"] for k, v in aiag[1]["recomputed_here"]["anova_full"].items() if "MS" in v}
    a = analyze(aiag_data, GrrSettings(keep_interaction=True))
    vc = a.table.variance
    assert vc["part:operator"] == 0.0 and any("part:operator variance estimate" in n for n in a.notes)
    assert vc["operator"] == pytest.approx((ms["operator"] - ms["part:operator"]) / 30)
    assert vc["part"] == pytest.approx((ms["part"] - ms["part:operator"]) / 9)
    assert vc["repeatability"] == pytest.approx(ms["repeatability"])
    assert a.ci["part:operator"].var_lo == 0.0


def test_one_sided_pct_tolerance(aiag_data: CrossedData) -> None:
    t = analyze(aiag_data, tolerance=Tolerance(limit=4.0)).table
    mean = float(aiag_data.values.mean())
    assert t.pct_tolerance is not None
    assert t.pct_tolerance["total_grr"] == pytest.approx(
        100 * 3 * (t.std_dev["total_grr"] or 0) / (4.0 - mean)
    )


@pytest.mark.parametrize("method", [mls_interval, satterthwaite_interval])
def test_single_mean_square_gives_exact_chi_square_interval(method: Any) -> None:
    combo = LinearCombination({"E": 1.0}, {"E": MeanSquare(0.04, 20)})
    iv = method(combo, 0.95)
    assert iv.var_lo == pytest.approx(20 * 0.04 / stats.chi2.ppf(0.975, 20))
    assert iv.var_hi == pytest.approx(20 * 0.04 / stats.chi2.ppf(0.025, 20))


def test_mls_reproducibility_interval_covers_at_its_level() -> None:
    """Full-model reproducibility (two positive, one negative mean square) by simulated mean squares.

    Each tail of a 90 % interval should miss at most about 5 %; without the G* cross term between
    the two positive mean squares the lower limit misses about 7 % here.
    """
    rng = np.random.default_rng(3)
    p, o, n, s_o, s_po, s_e = 3, 3, 3, 0.0, 0.05, 0.01
    df = {"O": o - 1, "PO": (p - 1) * (o - 1), "E": p * o * (n - 1)}
    expect = {"O": s_e + n * s_po + p * n * s_o, "PO": s_e + n * s_po, "E": s_e}
    low_miss = high_miss = 0
    trials = 800
    for _ in range(trials):
        ms = {k: MeanSquare(expect[k] * rng.chisquare(df[k]) / df[k], df[k]) for k in df}
        iv = mls_interval(
            LinearCombination({"O": 1 / (p * n), "PO": (p - 1) / (p * n), "E": -1 / n}, ms), 0.90
        )
        low_miss += (iv.var_lo or 0.0) > s_o + s_po
        high_miss += (iv.var_hi or 0.0) < s_o + s_po
    assert low_miss / trials < 0.06 and high_miss / trials < 0.06


def test_satterthwaite_is_selectable(aiag_data: CrossedData) -> None:
    mls = analyze(aiag_data).ci["total_grr"]
    sat = analyze(aiag_data, GrrSettings(ci_method=CiMethod.SATTERTHWAITE)).ci["total_grr"]
    assert sat.var_lo is not None and sat.var_hi is not None and mls.var_lo is not None
    assert sat.var_lo < 0.0914 < sat.var_hi and sat.var_lo != pytest.approx(mls.var_lo)


def test_aiag_k_tables_are_one_over_d2_star() -> None:
    for m, k in constants.AIAG_K3.items():
        assert round(1 / constants.D2_STAR_G1[m], 4) == k
    for m, k in constants.AIAG_K2.items():
        assert round(1 / constants.D2_STAR_G1[m], 4) == k
    for m, k in constants.AIAG_K1.items():
        assert round(1 / constants.D2[m], 4) == k
    assert constants.k3(12) == round(1 / 3.35016, 4) and constants.k3(21) is None


def test_chart_constants_agree_with_d2_and_d3() -> None:
    for m in constants.D4:
        d2, d3 = constants.D2[m], math.sqrt(constants.D2_STAR_G1[m] ** 2 - constants.D2[m] ** 2)
        assert constants.D4[m] == pytest.approx(1 + 3 * d3 / d2, abs=2e-3), m
        assert constants.D3[m] == pytest.approx(max(0.0, 1 - 3 * d3 / d2), abs=2e-3), m
        assert constants.A2[m] == pytest.approx(3 / (d2 * math.sqrt(m)), abs=2e-3), m


def test_d2_star_is_root_mean_square_range() -> None:
    rng = np.random.default_rng(0)
    for m in (2, 5, 10):
        r = np.ptp(rng.normal(size=(200_000, m)), axis=1)
        assert math.sqrt(np.mean(r**2)) == pytest.approx(constants.D2_STAR_G1[m], rel=5e-3)
        assert np.mean(r) == pytest.approx(constants.D2[m], rel=5e-3)


@pytest.mark.parametrize(
    ("pct", "n", "level"),
    [
        (9.99, 8, VerdictLevel.ACCEPTABLE),
        (10.0, 8, VerdictLevel.CONDITIONAL),
        (30.0, 8, VerdictLevel.CONDITIONAL),
        (30.01, 8, VerdictLevel.UNACCEPTABLE),
        (5.0, 4, VerdictLevel.UNACCEPTABLE),
        (5.0, None, VerdictLevel.ACCEPTABLE),
    ],
)
def test_verdict_boundaries(pct: float, n: int | None, level: VerdictLevel) -> None:
    assert judge(pct, None, n).level is level
    assert judge(99.0, pct, n).level is level


def test_ndc_rule() -> None:
    assert ndc(1.0, 0.3) == (4, pytest.approx(4.7))
    assert ndc(0.01, 1.0)[0] == 1
    assert ndc(1.0, 0.0) == (None, None)


def test_negative_av_under_the_root_is_zero() -> None:
    values = np.array([[[0.0, 1.0], [1.0, 0.0]], [[5.0, 6.0], [6.0, 5.0]]])  # equal operator means
    xr = average_and_range(_crossed(values))
    assert xr.x_diff == 0.0 and xr.av == 0.0 and any("AV set to 0" in n for n in xr.notes)
    assert xr.grr == pytest.approx(xr.ev)


def test_interaction_pooled_at_p_equal_to_alpha(aiag_data: CrossedData) -> None:
    p = crossed_anova(aiag_data).full.rows["part:operator"].p
    assert p is not None
    assert crossed_anova(aiag_data, alpha=p).interaction_pooled  # Minitab: p >= alpha pools
    assert not crossed_anova(aiag_data, alpha=math.nextafter(p, 1.0)).interaction_pooled
