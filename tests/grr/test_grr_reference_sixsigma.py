"""The R SixSigma package's ss.rr() example (ss.data.rr, time1) reproduced to its printed digits."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest

from calibtool.grr.analysis import GrrSettings, analyze
from calibtool.grr.anova import crossed_anova
from calibtool.grr.components import Tolerance
from calibtool.grr.data import CrossedData

Ref = tuple[Path, dict[str, Any]]
SOURCE = {
    "prototype": "part",
    "operator": "operator",
    "prototype:operator": "part:operator",
    "repeatability": "repeatability",
    "total": "total",
}
COMPONENT = {"part_to_part": "part"}


def _check_table(rows: dict, published: dict, tol: dict) -> None:
    for pub_name, want in published.items():
        row = rows[SOURCE[pub_name]]
        assert row.df == want["DF"], pub_name
        assert row.ss == pytest.approx(want["SS"], abs=tol["SS_MS"]), pub_name
        if "MS" in want:
            assert row.ms == pytest.approx(want["MS"], abs=tol["SS_MS"]), pub_name
        if "F" in want:
            assert row.f == pytest.approx(want["F"], abs=tol["F"]), pub_name
            assert row.p == pytest.approx(want["p"], abs=max(tol["p"], 0.5 * 10 ** -_decimals(want["p"]))), (
                pub_name
            )


def _decimals(x: float) -> int:
    """Decimal places printed in the published figure (0.308 -> 3, 8.56e-07 -> 9)."""
    return -int(Decimal(str(x)).as_tuple().exponent)


def test_anova_tables(sixsigma: Ref, sixsigma_data: CrossedData) -> None:
    pub, tol = sixsigma[1]["published"], sixsigma[1]["suggested_test_tolerances"]
    anova = crossed_anova(sixsigma_data, alpha=0.05)
    _check_table(anova.full.rows, pub["anova_full"], tol)
    assert anova.interaction_pooled is pub["interaction_removed"] is True
    assert anova.reduced is not None
    _check_table(anova.reduced.rows, pub["anova_reduced"], tol)


def test_components_percentages_and_ndc(sixsigma: Ref, sixsigma_data: CrossedData) -> None:
    pub, tol = sixsigma[1]["published"], sixsigma[1]["suggested_test_tolerances"]
    t = analyze(sixsigma_data, GrrSettings(k=6.0), Tolerance(width=1.1)).table
    for name, want in pub["varcomp"].items():
        assert t.variance[COMPONENT.get(name, name)] == pytest.approx(want, abs=tol["varcomp"]), name
    for name, want in pub["std_dev"].items():
        assert t.std_dev[COMPONENT.get(name, name)] == pytest.approx(want, abs=5e-9), name
    for name, want in pub["study_var_6sd"].items():
        assert t.study_var[COMPONENT.get(name, name)] == pytest.approx(want, abs=5e-8), name
    for field, table in (
        ("pct_contribution", t.pct_contribution),
        ("pct_study_var", t.pct_study_var),
        ("pct_tolerance_tol_1.1_docs", t.pct_tolerance),
    ):
        assert table is not None
        for name, want in pub[field].items():
            assert table[COMPONENT.get(name, name)] == pytest.approx(want, abs=tol["percent"]), (field, name)
    assert t.ndc == pub["ndc"] == 2


def test_pct_tolerance_with_the_packages_test_tolerance(sixsigma: Ref, sixsigma_data: CrossedData) -> None:
    pub, tol = sixsigma[1]["published"], sixsigma[1]["suggested_test_tolerances"]
    pct = analyze(sixsigma_data, tolerance=Tolerance(width=0.8 - 0.7)).table.pct_tolerance
    assert pct is not None
    for name, want in pub["pct_tolerance_tol_0.1_tests"].items():
        assert pct[COMPONENT.get(name, name)] == pytest.approx(want, abs=tol["percent"]), name


def test_verdict_uses_pct_tolerance_when_given(sixsigma_data: CrossedData) -> None:
    with_tol = analyze(sixsigma_data, tolerance=Tolerance(width=1.1)).verdict
    without = analyze(sixsigma_data).verdict
    assert (with_tol.metric, round(with_tol.value, 2)) == ("pct_tolerance", 80.69)
    assert (without.metric, round(without.value, 2)) == ("pct_study_var", 50.38)
    assert with_tol.level.value == without.level.value == "unacceptable"
