"""The content of the Gauge R&R report (Markdown and HTML) as document blocks."""

from __future__ import annotations

import math

from calibtool import __version__
from calibtool.grr.analysis import ParameterAnalysis
from calibtool.grr.anova import AnovaTable, CrossedAnova
from calibtool.grr.result import GrrStudyResult
from calibtool.grr.study import UNITS_NOTE
from calibtool.report.grr_document import Block, Bullets, Heading, Image, Paragraph, Table

LABELS = {
    "total_grr": "Total Gage R&R",
    "repeatability": "Repeatability",
    "reproducibility": "Reproducibility",
    "operator": "Operator",
    "part:operator": "Part x Operator",
    "part": "Part-to-Part",
    "total": "Total Variation",
}
ORDER = ("total_grr", "repeatability", "reproducibility", "operator", "part:operator", "part", "total")


def num(x: float | None, sig: int = 5) -> str:
    """``x`` to ``sig`` significant digits; '-' for None or non-finite."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{sig}g}"


def pct(x: float | None) -> str:
    """A percentage with two decimals."""
    return "-" if x is None or not math.isfinite(x) else f"{x:.2f}"


def pval(p: float | None) -> str:
    """A p-value with three decimals, '<0.001' below."""
    if p is None:
        return "-"
    return "<0.001" if p < 0.0005 else f"{p:.3f}"


def chart_path(name: str) -> str:
    """Relative path of a parameter's six-panel PNG."""
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in name)
    return f"charts/{safe}.png"


def _anova_table(t: AnovaTable) -> Table:
    rows = tuple((k, str(r.df), num(r.ss), num(r.ms), num(r.f, 4), pval(r.p)) for k, r in t.rows.items())
    return Table(("Source", "DF", "SS", "MS", "F", "P"), rows)


def _anova_blocks(a: ParameterAnalysis) -> list[Block]:
    if not isinstance(a.anova, CrossedAnova):
        return [Heading(3, "ANOVA, parts nested in operators"), _anova_table(a.anova.table)]
    blocks: list[Block] = [Heading(3, "Two-way ANOVA with interaction"), _anova_table(a.anova.full)]
    if a.anova.reduced is not None:
        blocks += [Heading(3, "Two-way ANOVA without interaction"), _anova_table(a.anova.reduced)]
    return blocks


def _components_table(a: ParameterAnalysis) -> Table:
    t = a.table
    tol = t.pct_tolerance
    rows = []
    for key in ORDER:
        if t.variance[key] is None:
            continue
        rows.append(
            (
                LABELS[key],
                num(t.variance[key]),
                pct(t.pct_contribution[key]),
                num(t.std_dev[key]),
                num(t.study_var[key]),
                pct(t.pct_study_var[key]),
                pct(None if tol is None else tol[key]),
            )
        )
    k = f"{a.settings.k:g}"
    return Table(
        ("Source", "VarComp", "%Contribution", "StdDev", f"StudyVar ({k} SD)", "%Study Var", "%Tolerance"),
        tuple(rows),
    )


def _ci_table(a: ParameterAnalysis) -> Table:
    rows = []
    for key in ORDER:
        if key not in a.ci:
            continue
        iv = a.ci[key]
        rows.append(
            (
                LABELS[key],
                num(a.table.std_dev[key]),
                num(iv.sd_lo),
                num(iv.sd_hi),
                num(iv.var_lo),
                num(iv.var_hi),
            )
        )
    return Table(("Source", "StdDev", "SD lower", "SD upper", "VarComp lower", "VarComp upper"), tuple(rows))


def _xbar_r_blocks(a: ParameterAnalysis) -> list[Block]:
    xr = a.xbar_r
    if xr is None:
        return []
    rows = (
        ("EV (repeatability)", num(xr.ev), pct(xr.pct_ev)),
        ("AV (reproducibility)", num(xr.av), pct(xr.pct_av)),
        ("GRR", num(xr.grr), pct(xr.pct_grr)),
        ("PV (part variation)", num(xr.pv), pct(xr.pct_pv)),
        ("TV (total)", num(xr.tv), "100.00"),
    )
    per_op = tuple((op, num(xr.r_bar[op]), num(xr.xbar[op])) for op in xr.r_bar)
    ooc = [
        f"operator {o.operator}, part {o.part}: R = {num(o.range)} beyond {o.limit}"
        for o in xr.out_of_control
    ]
    text = (
        f"K1 {xr.k1}, K2 {xr.k2}, K3 {xr.k3}; R-barbar {num(xr.r_barbar)}, X-diff {num(xr.x_diff)}, "
        f"R-p {num(xr.r_p)}, UCL_R {num(xr.ucl_r)}, LCL_R {num(xr.lcl_r)}; "
        f"ndc {xr.ndc if xr.ndc else 'unbounded'}"
    )
    blocks: list[Block] = [
        Heading(3, "Average-and-Range method (AIAG)"),
        Table(("Source", "Sigma", "% of TV"), rows),
        Table(("Operator", "R-bar", "X-bar"), per_op),
        Paragraph(text),
    ]
    if ooc:
        blocks.append(Bullets(tuple(ooc)))
    return blocks


def _bias_blocks(a: ParameterAnalysis) -> list[Block]:
    if not a.bias:
        return []
    rows = tuple((b.operator, num(b.mean), num(b.sd), str(b.n)) for b in a.bias)
    return [Heading(3, f"Bias against truth [{a.unit}]"), Table(("Operator", "Mean", "SD", "n"), rows)]


def parameter_blocks(a: ParameterAnalysis, with_chart: bool) -> list[Block]:
    """The section of one parameter."""
    unit = f" [{a.unit}]" if a.unit else ""
    ndc = "unbounded" if a.table.ndc is None else str(a.table.ndc)
    blocks: list[Block] = [Heading(2, f"{a.name}{unit}")]
    blocks.append(
        Paragraph(f"Verdict: {a.verdict.level.value.upper()}: " + "; ".join(a.verdict.reasons) + ".")
    )
    if with_chart:
        blocks.append(Image(chart_path(a.name), f"Gauge R&R charts of {a.name}"))
    blocks += _anova_blocks(a)
    blocks += [
        Heading(3, "Variance components"),
        _components_table(a),
        Paragraph(f"Number of distinct categories: {ndc}"),
    ]
    level = f"{100 * a.settings.ci_level:g} %"
    blocks += [
        Heading(3, f"{level} confidence intervals ({a.settings.ci_method.value.upper()})"),
        _ci_table(a),
    ]
    blocks += _xbar_r_blocks(a) + _bias_blocks(a)
    if a.notes:
        blocks += [Heading(3, "Notes"), Bullets(a.notes)]
    return blocks


def summary_table(result: GrrStudyResult) -> Table:
    """One row per parameter with its verdict."""
    rows = []
    for a, r in zip(result.parameters, result.summary(), strict=True):
        ndc = "unbounded" if r.ndc is None else str(r.ndc)
        rows.append(
            (
                r.parameter,
                r.unit or "-",
                num(a.table.std_dev["total_grr"]),
                pct(r.pct_study_var_total_grr),
                pct(r.pct_tolerance_total_grr),
                ndc,
                r.verdict,
            )
        )
    return Table(
        ("Parameter", "Unit", "SD GRR", "%Study Var GRR", "%Tolerance GRR", "ndc", "Verdict"), tuple(rows)
    )


def document(result: GrrStudyResult, with_charts: bool) -> list[Block]:
    """The whole report."""
    s = result.settings
    units = (f"units: {UNITS_NOTE}",) if result.input_kind.startswith("study") else ()
    blocks: list[Block] = [
        Heading(1, "Gauge R&R study"),
        Paragraph(f"Input: {result.input_path} ({result.input_kind}); calibtool {__version__}."),
        Heading(2, "Method and conventions"),
        Bullets(tuple(f"{k}: {v}" for k, v in s.conventions().items()) + units),
        Heading(2, "Summary"),
        summary_table(result),
    ]
    notes = list(result.notes) + [f"{n} not analysed: {r}" for n, r in result.skipped]
    if notes:
        blocks += [Heading(2, "Study notes"), Bullets(tuple(notes))]
    for a in result.parameters:
        blocks += parameter_blocks(a, with_charts)
    return blocks
