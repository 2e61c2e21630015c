"""Plain-data layout of a parameter's analysis (one entry of grr.json's ``parameters``).

```
unit, design, n_parts, n_operators, n_trials, parts, operators, mean
anova: {design, full: {source: {df, ss, ms, f, p}}, reduced: {...} | null, interaction_pooled}
    crossed sources: part, operator, part:operator, repeatability, total (part:operator null in
    the reduced table); nested: operator, part(operator), repeatability, total
variance_components, std_dev, study_var, pct_contribution, pct_study_var, pct_tolerance:
    {repeatability, reproducibility, operator, part:operator, total_grr, part, total}
    (part:operator null when pooled or nested; pct_tolerance null without a tolerance)
tolerance: {kind, width, limit} | null;  ndc, ndc_raw
ci: {method, level, components: {component: {var: [lo, hi], sd: [lo, hi]} | null}}
xbar_r: {ev, av, grr, pv, tv, pct_ev, pct_av, pct_grr, pct_pv, ndc, ndc_raw, r_bar, xbar, r_barbar,
         x_diff, r_p, k1, k2, k3, ucl_r, lcl_r, out_of_control: [{operator, part, range, limit}],
         notes} | null (nested design)
verdict: {level, metric, value, ndc, reasons};  bias: {operator: {mean, sd, n}} | null;  notes
```
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np

from calibtool.grr.anova import CrossedAnova, NestedAnova
from calibtool.grr.components import COMPONENT_KEYS
from calibtool.grr.data import CrossedData

if TYPE_CHECKING:
    from calibtool.grr.analysis import ParameterAnalysis
    from calibtool.grr.anova import AnovaTable
    from calibtool.grr.xbar_r import AverageRange


def _table(table: AnovaTable | None, with_interaction: bool) -> dict[str, Any] | None:
    if table is None:
        return None
    rows: dict[str, Any] = {k: r.to_dict() for k, r in table.rows.items()}
    if with_interaction and "part:operator" not in rows:
        rows = {k: rows.get(k) for k in ("part", "operator", "part:operator", "repeatability", "total")}
    return rows


def _anova(anova: CrossedAnova | NestedAnova) -> dict[str, Any]:
    if isinstance(anova, NestedAnova):
        return {
            "design": "nested",
            "full": _table(anova.table, False),
            "reduced": None,
            "interaction_pooled": None,
        }
    return {
        "design": "crossed",
        "full": _table(anova.full, True),
        "reduced": _table(anova.reduced, True),
        "interaction_pooled": anova.interaction_pooled,
    }


def _xbar_r(xr: AverageRange | None) -> dict[str, Any] | None:
    if xr is None:
        return None
    out = asdict(xr)
    out["out_of_control"] = [asdict(o) for o in xr.out_of_control]
    out["notes"] = list(xr.notes)
    return out


def _design_info(a: ParameterAnalysis) -> dict[str, Any]:
    data = a.data
    values = data.values
    if isinstance(data, CrossedData):
        parts: list[Any] = list(data.parts)
        n_parts = len(data.parts)
    else:
        parts = [list(p) for p in data.part_labels]
        n_parts = len(data.part_labels) * len(data.part_labels[0])
    return {
        "unit": a.unit,
        "design": data.design.value,
        "n_parts": n_parts,
        "n_operators": len(data.operators),
        "n_trials": data.n_trials,
        "parts": parts,
        "operators": list(data.operators),
        "mean": float(np.mean(values)),
    }


def analysis_to_dict(a: ParameterAnalysis) -> dict[str, Any]:
    """The grr.json entry of one parameter (layout in the module doc)."""
    t = a.table
    ci = {k: (a.ci[k].to_dict() if k in a.ci else None) for k in COMPONENT_KEYS}
    return {
        **_design_info(a),
        "anova": _anova(a.anova),
        "variance_components": t.variance,
        "std_dev": t.std_dev,
        "study_var": t.study_var,
        "pct_contribution": t.pct_contribution,
        "pct_study_var": t.pct_study_var,
        "pct_tolerance": t.pct_tolerance,
        "tolerance": None if a.tolerance is None else a.tolerance.to_dict(),
        "ndc": t.ndc,
        "ndc_raw": t.ndc_raw,
        "ci": {"method": a.settings.ci_method.value, "level": a.settings.ci_level, "components": ci},
        "xbar_r": _xbar_r(a.xbar_r),
        "verdict": a.verdict.to_dict(),
        "bias": {b.operator: b.to_dict() for b in a.bias} or None,
        "notes": list(a.notes),
    }
