"""``fleet.html``: one self-contained page, the flags and per robot its parameters' histories.

Each robot's figure (matplotlib, Agg canvas, embedded as base64 PNG) has one panel per parameter:
its value over the recordings minus the reference (the last ``ok`` calibration before the
current one, else the first recording), error bars of one sigma, and the band of plus or minus
one tolerance around the reference. matplotlib is imported inside the functions.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping
from datetime import datetime
from typing import Any

from calibtool.result import display_value

COLUMNS = 4
STATUS_MARKERS = {"ok": ("o", "tab:green"), "degenerate": ("s", "tab:orange"), "failed": ("x", "tab:red")}


def _png(fig: Any) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def robot_png(robot: Mapping[str, Any]) -> bytes | None:
    """The figure of one robot's ``fleet.json`` entry; None when it has no parameters."""
    from matplotlib.dates import AutoDateLocator, ConciseDateFormatter, date2num
    from matplotlib.figure import Figure

    params = robot["parameters"]
    if not params:
        return None
    ref_job = robot["comparison"]["reference"]
    rows = math.ceil(len(params) / COLUMNS)
    fig = Figure(figsize=(3.2 * COLUMNS, 1.9 * rows + 0.4), dpi=80)
    fig.subplots_adjust(
        left=0.06, right=0.99, bottom=0.6 / (1.9 * rows + 0.4), top=0.96, hspace=0.45, wspace=0.3
    )
    axes = fig.subplots(rows, COLUMNS, sharex=True, squeeze=False).ravel()
    locator = AutoDateLocator(minticks=2, maxticks=4)
    axes[0].xaxis.set_major_locator(locator)
    axes[0].xaxis.set_major_formatter(ConciseDateFormatter(locator))
    for ax in axes[len(params) :]:
        ax.set_visible(False)
    for ax, (label, entry) in zip(axes, params.items(), strict=False):
        h = entry["history"]
        ref = h["value"][h["job"].index(ref_job)] if ref_job in h["job"] else h["value"][0]
        scale, unit = display_value(1.0, entry["unit"])
        for status, (marker, colour) in STATUS_MARKERS.items():
            pts = [k for k, st in enumerate(h["status"]) if st == status]
            if not pts:
                continue
            t = date2num([datetime.fromisoformat(h["recorded"][k]) for k in pts])
            y = [(h["value"][k] - ref) * scale for k in pts]
            e = [0.0 if h["sigma"][k] is None else h["sigma"][k] * scale for k in pts]
            ax.errorbar(t, y, yerr=e, fmt=marker, color=colour, ms=3, lw=0.8, label=status)
        if entry["tolerance"] is not None:
            tol = entry["tolerance"] * scale
            ax.axhspan(-tol, tol, color="tab:blue", alpha=0.12, lw=0)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_title(f"{label} [{unit or '-'}]", fontsize=8)
        ax.tick_params(labelsize=6)
    return _png(fig)


def _flag_rows(robot: str, flags: list[Mapping[str, Any]]) -> str:
    rows = []
    for f in flags:
        cells = [
            robot,
            f["flag"],
            f["parameter"] or "-",
            "-" if f["change"] is None else f"{f['change']:.6g}",
            "-" if f["sigma"] is None else f"{f['sigma']:.3g}",
            f["since"],
            f.get("reason") or f.get("hint") or "",
        ]
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    return "\n".join(rows)


def fleet_html(report: Mapping[str, Any], plots: bool = True) -> str:
    """The page of a ``fleet.json`` report (``plots``: the per-robot figures)."""
    robots, rule = report["robots"], report["rule"]
    flag_rows = "\n".join(_flag_rows(name, r["flags"]) for name, r in robots.items() if r["flags"])
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>calibtool fleet report</title>",
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}</style></head><body>",
        "<h1>Fleet calibration report</h1>",
        f"<p>{len(robots)} robots, {len(report['flagged'])} flagged. Rule: re-calibrate when "
        f"{html.escape(rule['re-calibrate'])} (noise_sigmas = {rule['noise_sigmas']:g}).</p>",
        "<h2>Flags</h2>",
        "<table><tr><th>robot</th><th>flag</th><th>parameter</th><th>change (SI)</th><th>sigma (SI)</th>"
        "<th>since</th><th>detail</th></tr>" + (flag_rows or "<tr><td colspan=7>none</td></tr>") + "</table>",
    ]
    for name, r in robots.items():
        latest, ref = r["latest"], html.escape(str(r["comparison"]["reference"]))
        parts.append(
            f"<h2>{html.escape(name)}</h2><p>{r['recordings']} recordings; latest "
            f"{html.escape(latest['job'])} ({latest['status']}, {latest['recorded']}); reference: {ref}</p>"
        )
        png = robot_png(r) if plots else None
        if png is not None:
            data = base64.b64encode(png).decode("ascii")
            parts.append(
                f"<img alt='{html.escape(name)} parameter history' src='data:image/png;base64,{data}'>"
            )
    parts.append("</body></html>\n")
    return "\n".join(parts)
