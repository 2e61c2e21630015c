"""The AIAG MSA 4th ed. / Minitab crossed example reproduced to its printed digits."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from calibtool.grr.analysis import GrrSettings, analyze
from calibtool.grr.anova import crossed_anova
from calibtool.grr.components import Tolerance
from calibtool.grr.data import CrossedData
from calibtool.grr.xbar_r import average_and_range

Ref = tuple[Path, dict[str, Any]]
ROWS = {"part": "part", "operator": "operator", "part:operator": "part:operator"}


def test_full_anova_matches_minitab(aiag: Ref, aiag_data: CrossedData) -> None:
    pub, tol = aiag[1]["published"]["anova_full"], aiag[1]["suggested_test_tolerances"]
    full = crossed_anova(aiag_data).full.rows
    for src in ("part", "operator", "part:operator", "repeatability", "total"):
        row, want = full[src], pub[src]
        assert row.df == want["DF"]
        assert row.ss == pytest.approx(want["SS"], abs=tol["SS"])
        if "MS" in want:
            assert row.ms == pytest.approx(want["MS"], abs=tol["MS"])
        if "F" in want:
            assert row.f == pytest.approx(want["F"], abs=tol["F"])
            assert row.p == pytest.approx(want["p"], abs=tol["p"])
    assert full["repeatability"].f is None and full["total"].ms is None


def test_reduced_anova_pools_interaction(aiag: Ref, aiag_data: CrossedData) -> None:
    exp = aiag[1]
    anova = crossed_anova(aiag_data, alpha=0.05)
    assert anova.interaction_pooled is exp["recomputed_here"]["interaction_dropped"] is True
    assert anova.reduced is not None
    rep, pub = anova.reduced.rows["repeatability"], exp["published"]["anova_reduced_repeatability"]
    assert (rep.df, rep.ss, rep.ms) == (
        pub["DF"],
        pytest.approx(pub["SS"], abs=5e-4),
        pytest.approx(pub["MS"], abs=1e-5),
    )
    for src in ("part", "operator"):
        want = exp["recomputed_here"]["anova_reduced"][src]
        assert anova.reduced.rows[src].f == pytest.approx(want["F"], rel=1e-9)
        assert anova.reduced.rows[src].p == pytest.approx(want["p"], rel=1e-6)


def test_interaction_kept_when_alpha_exceeds_its_p(aiag_data: CrossedData) -> None:
    anova = crossed_anova(aiag_data, alpha=0.99)
    assert not anova.interaction_pooled and anova.reduced is None
    assert not crossed_anova(aiag_data, keep_interaction=True).interaction_pooled


def test_variance_components_and_percentages(aiag: Ref, aiag_data: CrossedData) -> None:
    pub, tol = aiag[1]["published"], aiag[1]["suggested_test_tolerances"]
    a = analyze(aiag_data, GrrSettings(), Tolerance(width=8.0))
    vc, t = a.table.variance, a.table
    key = {"part_to_part": "part"}
    for name, want in pub["varcomp"].items():
        assert vc[key.get(name, name)] == pytest.approx(want, abs=tol["varcomp"])
    for name, want in pub["pct_contribution"].items():
        assert t.pct_contribution[key.get(name, name)] == pytest.approx(want, abs=tol["percent"])
    for name, want in pub["pct_study_var"].items():
        assert t.pct_study_var[key.get(name, name)] == pytest.approx(want, abs=tol["percent"])
    assert t.pct_tolerance is not None
    for name, want in aiag[1]["recomputed_here"]["pct_tolerance_tol_8"].items():
        assert t.pct_tolerance[key.get(name, name)] == pytest.approx(want, abs=tol["percent"])
    assert t.pct_tolerance["total_grr"] == pytest.approx(22.68, abs=0.005)
    assert vc["part:operator"] is None
    assert t.ndc == pub["ndc_anova"] == 4


def test_pct_tolerance_mfgqc_width_6(aiag: Ref, aiag_data: CrossedData) -> None:
    a = analyze(aiag_data, GrrSettings(), Tolerance(width=6.0))
    assert a.table.pct_tolerance is not None
    want = aiag[1]["published"]["pct_tolerance_mfgqc_tol_6"]["total_grr"]
    assert a.table.pct_tolerance["total_grr"] == pytest.approx(want, abs=0.005)


def test_study_var_depends_on_k_but_percent_does_not(aiag_data: CrossedData) -> None:
    six = analyze(aiag_data, GrrSettings(k=6.0), Tolerance(width=8.0)).table
    old = analyze(aiag_data, GrrSettings(k=5.15), Tolerance(width=8.0)).table
    assert old.pct_study_var["total_grr"] == pytest.approx(six.pct_study_var["total_grr"])
    assert old.study_var["total_grr"] == pytest.approx(5.15 / 6 * (six.study_var["total_grr"] or 0))
    assert old.pct_tolerance and six.pct_tolerance
    assert old.pct_tolerance["total_grr"] == pytest.approx(5.15 / 6 * six.pct_tolerance["total_grr"])


def test_average_and_range_matches_aiag(aiag: Ref, aiag_data: CrossedData) -> None:
    pub = aiag[1]["published"]["xbar_r"]
    xr = average_and_range(aiag_data)
    for op, want in pub["R_bar"].items():
        assert xr.r_bar[op] == pytest.approx(want, abs=5e-4)
    for op, want in pub["Xbar"].items():
        assert xr.xbar[op] == pytest.approx(want, abs=5e-5)
    assert (xr.k1, xr.k2, xr.k3) == (pub["K1"], pub["K2"], pub["K3"])
    assert xr.r_barbar == pytest.approx(pub["R_barbar"], abs=5e-5)
    assert xr.x_diff == pytest.approx(pub["X_diff"], abs=1e-4)
    assert xr.r_p == pytest.approx(pub["R_p"], abs=5e-5)
    assert xr.ucl_r == pytest.approx(pub["UCL_R"], abs=5e-5)
    for name in ("EV", "AV", "GRR", "PV", "TV"):
        assert getattr(xr, name.lower()) == pytest.approx(pub[name], abs=5e-4), name
    for name in ("pct_EV", "pct_AV", "pct_GRR", "pct_PV"):
        assert getattr(xr, name.lower()) == pytest.approx(pub[name], abs=0.1), name
    assert xr.ndc == pub["ndc"] == 5


def test_out_of_control_range_is_operator_b_part_4(aiag_data: CrossedData) -> None:
    xr = average_and_range(aiag_data)
    assert [(o.operator, o.part, o.limit) for o in xr.out_of_control] == [("B", "4", "UCL_R")]
    assert xr.out_of_control[0].range == pytest.approx(1.03 - 0.01)


def test_ndc_differs_between_methods(aiag_data: CrossedData) -> None:
    a = analyze(aiag_data)
    assert a.xbar_r is not None
    assert (a.table.ndc, a.xbar_r.ndc) == (4, 5)


def test_mls_intervals_match_mfgqc(aiag: Ref, aiag_data: CrossedData) -> None:
    pub = aiag[1]["published"]["mls_ci_90pct_sd_scale_mfgqc"]
    ci = analyze(aiag_data, GrrSettings(ci_level=0.90)).ci
    keys = {"EV": "repeatability", "AV": "reproducibility", "GRR": "total_grr", "PV": "part"}
    for name, (lo, _, hi) in pub.items():
        iv = ci[keys[name]]
        assert iv.sd_lo == pytest.approx(lo, abs=5e-4), name
        assert iv.sd_hi == pytest.approx(hi, abs=5e-4), name


def test_mls_intervals_match_recomputed_digits(aiag: Ref, aiag_data: CrossedData) -> None:
    ref = aiag[1]["recomputed_here"]["mls_ci_90pct_pooled_model"]
    ci = analyze(aiag_data).ci
    keys = {
        "repeatability": "repeatability",
        "operator": "operator",
        "part": "part",
        "gauge": "total_grr",
        "total": "total",
    }
    for name, key in keys.items():
        assert ci[key].var_lo == pytest.approx(ref[name]["var_lo"], rel=1e-9), name
        assert ci[key].var_hi == pytest.approx(ref[name]["var_hi"], rel=1e-9), name
    assert math.sqrt(ref["gauge"]["var"]) == pytest.approx(analyze(aiag_data).table.std_dev["total_grr"])
