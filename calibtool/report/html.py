"""``report.html``: one self-contained page (figures embedded as base64 PNG) describing a result.

Top: the status and the undetermined directions in plain words. Then a table of every parameter
(value, initial, change, sigma, tolerance, verdict), the figures of :mod:`calibtool.report.plots`
(with the scan-to-map residual table under the map), timing and provenance.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

from calibtool import __version__
from calibtool.result import STATUS_WORDS, CalibrationResult, Observability, ParameterValue, format_quantity

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.name { text-align: left; font-family: monospace; }
.status { padding: 0.8em 1.2em; border-radius: 6px; margin: 1em 0; }
.status-ok { background: #e3f5e1; } .status-degenerate { background: #fff3d6; }
.status-failed { background: #fbe0e0; }
tr.weak td { background: #fff8e6; } tr.unobservable td { background: #eeeeee; color: #666; }
tr.over td.ratio { color: #b00; font-weight: bold; }
figure { margin: 2em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
code { font-size: 0.9em; } .missing { color: #777; font-style: italic; }
"""


def _status_section(result: CalibrationResult, deployment: str = "") -> str:
    status = result.status.value
    parts = [f"<p><b>Status: {escape(status)}</b>: {escape(STATUS_WORDS[result.status])}.</p>"]
    if deployment:
        parts.append(f"<p><b>Deployment</b>: {escape(deployment)}.</p>")
    if result.unobservable_directions:
        items = "".join(f"<li>{escape(d)}</li>" for d in result.unobservable_directions)
        parts.append(f"<p>Not determined by these logs:</p><ul>{items}</ul>")
    else:
        parts.append("<p>No direction was found undetermined by these logs.</p>")
    if result.floor is not None:
        parts.append(f"<p>Heights: {escape(result.floor.statement)}.</p>")
    if result.notes:
        items = "".join(f"<li>{escape(n)}</li>" for n in result.notes)
        parts.append(f"<p>Notes:</p><ul>{items}</ul>")
    rejected = {
        owner: ", ".join(f"{n} {why.replace('_', ' ')}" for why, n in r.items() if n)
        for owner, r in result.rejections.items()
    }
    if any(rejected.values()):
        items = "".join(f"<li>{escape(o)}: {escape(t)}</li>" for o, t in rejected.items() if t)
        parts.append(f"<p>Measurements left out or down-weighted:</p><ul>{items}</ul>")
    params = result.parameters()
    for verdict, words in (
        (Observability.WEAK, "only weakly determined"),
        (Observability.UNOBSERVABLE, "left at their prior"),
    ):
        names = [p.label for p in params if p.verdict is verdict]
        if names:
            parts.append(f"<p>Parameters {words}: <code>{escape(', '.join(names))}</code>.</p>")
    held: dict[str, list[str]] = {}
    for p in params:
        if p.verdict is Observability.NOT_ESTIMATED:
            held.setdefault(p.reason or "held at the initial guess", []).append(p.label)
    for why, names in held.items():
        parts.append(
            f"<p>Parameters not estimated: <code>{escape(', '.join(names))}</code> ({escape(why)}).</p>"
        )
    return f'<div class="status status-{escape(status)}">{"".join(parts)}</div>'


def _param_row(p: ParameterValue, tol: float | None) -> str:
    ratio = None if tol is None or p.sigma is None or tol <= 0 else p.sigma / tol
    change = None if p.initial is None else p.value - p.initial
    if change is not None and p.unit == "rad":
        change = math.remainder(change, 2.0 * math.pi)
    cls = [p.verdict.value] if p.verdict else []
    if ratio is not None and ratio > 1.0:
        cls.append("over")
    cells = [
        format_quantity(p.value, p.unit, 4),
        format_quantity(p.initial, p.unit, 4),
        format_quantity(change, p.unit, 4),
        format_quantity(p.sigma, p.unit, 4),
        format_quantity(tol, p.unit, 4),
    ]
    tds = "".join(f"<td>{escape(c)}</td>" for c in cells)
    ratio_td = f'<td class="ratio">{"-" if ratio is None else f"{ratio:.2f}"}</td>'
    verdict = p.verdict.value if p.verdict else "not assessed"
    return (
        f'<tr class="{" ".join(cls)}"><td class="name">{escape(p.label)}</td>{tds}{ratio_td}'
        f"<td>{escape(verdict)}</td></tr>"
    )


def _parameter_table(result: CalibrationResult) -> str:
    data = result.report_data
    head = "".join(
        f"<th>{h}</th>"
        for h in ("parameter", "value", "initial", "change", "sigma", "tolerance", "sigma / tol", "verdict")
    )
    rows = [
        _param_row(p, None if data is None else data.tolerance(p.owner, p.name)) for p in result.parameters()
    ]
    note = (
        "<p>Translations in mm, angles in degrees (URDF roll, pitch, yaw of T_base_sensor), "
        "scales unitless.</p>"
    )
    return f"<h2>Parameters</h2>{note}<table><tr>{head}</tr>{''.join(rows)}</table>"


def _figure_html(key: str, caption: str, png: bytes | None) -> str:
    if png is None:
        return (
            f'<figure id="fig-{key}"><figcaption>{escape(caption)}</figcaption>'
            '<p class="missing">No data for this figure.</p></figure>'
        )
    b64 = base64.b64encode(png).decode("ascii")
    return (
        f'<figure id="fig-{key}"><img alt="{escape(key)}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{escape(caption)}</figcaption></figure>"
    )


def _mm(value_m: float) -> str:
    return "-" if not math.isfinite(value_m) else f"{1000.0 * value_m:.1f}"


def _map_consistency_table(result: CalibrationResult) -> str:
    """Per sensor, the scan-to-map residual before and after calibration (mm), or nothing."""
    if not result.map_consistency:
        return ""
    from calibtool.report.map_consistency import MAX_RESIDUAL_M

    head = "".join(
        f"<th>{h}</th>"
        for h in ("sensor", "median before", "median after", "p90 before", "p90 after", "points")
    )
    rows = "".join(
        f'<tr><td class="name">{escape(name)}</td><td>{_mm(m.before_median_m)}</td>'
        f"<td>{_mm(m.after_median_m)}</td><td>{_mm(m.before_p90_m)}</td><td>{_mm(m.after_p90_m)}</td>"
        f"<td>{m.n_points}</td></tr>"
        for name, m in result.map_consistency.items()
    )
    note = (
        "<p>Scan-to-map residual (mm): each keyframe's map points (floor removed) against the nearest "
        "point of the sensor's other keyframes, before (initial extrinsics, wheel odometry) and after "
        f"(calibrated extrinsics, optimized trajectory); capped at {1000.0 * MAX_RESIDUAL_M:.0f} mm, "
        "points with no neighbour that close in either map left out. Smaller after: the scans agree "
        "better.</p>"
    )
    return f'<div id="map-consistency">{note}<table><tr>{head}</tr>{rows}</table></div>'


def _kv_table(rows: Mapping[str, Any]) -> str:
    body = "".join(
        f'<tr><td class="name">{escape(str(k))}</td><td>{escape(str(v))}</td></tr>' for k, v in rows.items()
    )
    return f"<table>{body}</table>"


def _provenance_section(result: CalibrationResult, files: Sequence[str]) -> str:
    prov = result.provenance
    parts = ["<h2>Timing</h2>", _kv_table({k: f"{v:.2f} s" for k, v in result.timing_s.items()})]
    parts += [
        "<h2>Provenance</h2>",
        _kv_table({k: prov[k] for k in ("command", "seed", "calibtool", "created_utc") if k in prov}),
    ]
    inputs = prov.get("inputs") or []
    if inputs:
        rows = "".join(
            f'<tr><td class="name">{escape(str(i.get("path")))}</td>'
            f"<td>{escape(str(i.get('size_bytes')))}</td>"
            f'<td class="name">{escape(str(i.get("sha256")))}</td></tr>'
            for i in inputs
        )
        parts.append(f"<table><tr><th>input</th><th>bytes</th><th>sha256</th></tr>{rows}</table>")
    if prov.get("dependencies"):
        parts += ["<h3>Dependencies</h3>", _kv_table(prov["dependencies"])]
    if files:
        links = "".join(f'<li><a href="{escape(f)}">{escape(f)}</a></li>' for f in files)
        parts.append(f"<h2>Files of this run</h2><ul>{links}</ul>")
    return "".join(parts)


def report_html(
    result: CalibrationResult,
    figures: Mapping[str, bytes | None],
    captions: Mapping[str, str],
    files: Sequence[str] = (),
    deployment: str = "",
) -> str:
    """The report page; ``figures`` maps a figure key to PNG bytes (None: no data), in page order.

    deployment: what the run's status means for its deployable files, shown with the status."""
    sensors = ", ".join(f"{s.name} ({s.type.value}, {s.topic})" for s in result.sensors.values())
    body = [
        "<h1>Calibration report</h1>",
        f"<p>calibtool {escape(__version__)}; base frame <code>{escape(result.base_frame)}</code>; "
        f"sensors: {escape(sensors or 'none')}.</p>",
        _status_section(result, deployment),
        _parameter_table(result),
        *(
            _figure_html(k, captions.get(k, k), png) + (_map_consistency_table(result) if k == "map" else "")
            for k, png in figures.items()
        ),
        _provenance_section(result, files),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>calibtool report: {escape(result.status.value)}</title><style>{_CSS}</style></head>\n"
        "<body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
