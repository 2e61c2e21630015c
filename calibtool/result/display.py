"""Display of results: SI values in display units (mm, deg), status words, a plain-text summary."""

from __future__ import annotations

import math

from calibtool.result.records import CalibrationResult, ResultStatus


def display_value(value: float, unit: str) -> tuple[float, str]:
    """An SI value in its display unit: metres as ``mm``, radians as ``deg``, seconds as ``ms``,
    others unchanged."""
    if unit in ("m", "s"):
        return value * 1e3, "mm" if unit == "m" else "ms"
    if unit == "rad":
        return math.degrees(value), "deg"
    if unit == "rad/m":
        return math.degrees(value), "deg/m"
    return value, ""


def format_quantity(value: float | None, unit: str, digits: int = 3) -> str:
    """``value`` (SI) as text in its display unit, e.g. ``12.345 mm``, ``0.500 deg``; ``-`` for None."""
    if value is None:
        return "-"
    shown, disp = display_value(value, unit)
    return f"{shown:.{digits}f} {disp}" if disp else f"{shown:.{digits + 3}f}"


STATUS_WORDS: dict[ResultStatus, str] = {
    ResultStatus.OK: "the solve converged and the data determine every parameter within its tolerance",
    ResultStatus.DEGENERATE: (
        "the solve converged, but the data leave some parameters undetermined (held at their initial "
        "guess) or determine them only to more than their tolerance (weak)"
    ),
    ResultStatus.FAILED: "the solve failed; the values are not a calibration",
}


def result_summary_text(result: CalibrationResult) -> str:
    """A plain-text summary: status, unobservable directions and every parameter with sigma."""
    lines = [f"status: {result.status.value} ({STATUS_WORDS[result.status]})"]
    lines += [f"  not determined: {d}" for d in result.unobservable_directions]
    lines += [f"  note: {n}" for n in result.notes]
    if result.floor is not None:
        lines.append(f"  z: {result.floor.statement}")
    lines.append(f"{'parameter':<28} {'value':>16} {'sigma':>14}  verdict")
    for p in result.parameters():
        verdict = p.verdict.value if p.verdict else "-"
        if p.reason:
            verdict += f" ({p.reason})"
        value, sigma = format_quantity(p.value, p.unit), format_quantity(p.sigma, p.unit)
        lines.append(f"{p.label:<28} {value:>16} {sigma:>14}  {verdict}")
    return "\n".join(lines)
