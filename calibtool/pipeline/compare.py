"""``calibtool compare RESULT TRUTH``: a calibration against a reference, parameter by parameter.

RESULT is a ``result.json`` (with sigmas and verdicts), a ``calibration.yaml`` or a run directory;
TRUTH a ``LOG.truth.yaml`` or a ``calibration.yaml`` (a ``result.json`` works too). For every sensor
in both: ``x y z roll pitch yaw`` of ``T_base_sensor`` (estimate minus truth, angles wrapped to
[-pi, pi)) and the clock offset ``time_offset_s`` where both give it, whether ``|error| <= 3
sigma``, and the total translation error (m) and rotation error
(rad, angle of ``R_true^T R_est``). Odometry is compared in the result's model, through the truth's
``odometry.equivalent`` when its own model differs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from calibtool.errors import CalibtoolError
from calibtool.geometry import PARAM_NAMES_6DOF, pose_error, vec6_from_T, wrap_angle_rad
from calibtool.result import (
    ANGLE_PARAMS,
    Calibration,
    format_quantity,
    load_calibration,
    load_result,
    param_unit,
)

COLUMNS: tuple[str, ...] = (
    "parameter",
    "estimate",
    "truth",
    "error",
    "sigma",
    "|error| <= 3 sigma",
    "verdict",
)


@dataclass(frozen=True)
class ParamComparison:
    """One parameter, SI values: ``error`` is estimate - truth; ``unit`` is 'm', 'rad' or ''.

    within_3sigma: ``|error| <= 3 sigma``, None without a sigma or for a parameter the result did not
    estimate (verdict ``not_estimated``: held at its guess). observable: the result's verdict.
    """

    owner: str
    name: str
    unit: str
    estimate: float
    truth: float
    error: float
    sigma: float | None
    within_3sigma: bool | None
    observable: str | None

    @property
    def label(self) -> str:
        """``<sensor>.<param>`` or ``odometry.<param>``."""
        return f"{self.owner}.{self.name}"

    def row(self) -> list[str]:
        """Table cells in :data:`COLUMNS` order; translations in mm, angles in degrees."""
        flag = "-" if self.within_3sigma is None else "yes" if self.within_3sigma else "NO"
        values = (self.estimate, self.truth, self.error, self.sigma)
        return [self.label, *(format_quantity(v, self.unit, 4) for v in values), flag, self.observable or "-"]


@dataclass(frozen=True)
class SensorComparison:
    """Whole-pose error of one sensor: translation (m) and rotation angle of ``R_true^T R_est`` (rad)."""

    sensor: str
    translation_error_m: float
    rotation_error_rad: float


@dataclass(frozen=True)
class Comparison:
    """The outcome of :func:`compare`; ``to_dict`` for ``--json``, ``rows`` and ``pretty_str`` for tables."""

    result_source: str
    truth_source: str
    params: tuple[ParamComparison, ...]
    sensors: tuple[SensorComparison, ...]
    only_in_result: tuple[str, ...] = ()
    only_in_truth: tuple[str, ...] = ()
    odometry_model: str | None = None
    notes: tuple[str, ...] = ()

    def rows(self) -> list[list[str]]:
        """One row of strings per parameter, in :data:`COLUMNS` order."""
        return [p.row() for p in self.params]

    def summary(self) -> dict[str, Any]:
        """``all_within_3sigma`` (None when no sigma), counts, max errors (SI) and the worst parameter."""
        checked = [p for p in self.params if p.within_3sigma is not None]
        ratios = [(abs(p.error) / p.sigma, p.label) for p in checked if p.sigma]
        return {
            "all_within_3sigma": None if not checked else all(p.within_3sigma for p in checked),
            "n_checked": len(checked),
            "n_outside_3sigma": sum(1 for p in checked if not p.within_3sigma),
            "max_translation_error_m": max((s.translation_error_m for s in self.sensors), default=None),
            "max_rotation_error_rad": max((s.rotation_error_rad for s in self.sensors), default=None),
            "worst_in_sigma": None
            if not ratios
            else {"parameter": max(ratios)[1], "error_over_sigma": max(ratios)[0]},
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data, SI units (m, rad), for ``calibtool compare --json``."""
        return {
            "result": self.result_source,
            "truth": self.truth_source,
            "parameters": [{"parameter": p.label, **asdict(p)} for p in self.params],
            "sensors": [asdict(s) for s in self.sensors],
            "only_in_result": list(self.only_in_result),
            "only_in_truth": list(self.only_in_truth),
            "odometry_model": self.odometry_model,
            "notes": list(self.notes),
            "summary": self.summary(),
        }

    def pretty_str(self) -> str:
        """A text table of every parameter, per-sensor errors, the summary and the notes."""
        table = [list(COLUMNS), *self.rows()]
        widths = [max(len(r[i]) for r in table) for i in range(len(COLUMNS))]
        lines = [
            "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
            for r in table
        ]
        for s in self.sensors:
            lines.append(
                f"{s.sensor}: translation error {s.translation_error_m * 1e3:.3f} mm, "
                f"rotation error {math.degrees(s.rotation_error_rad):.4f} deg"
            )
        lines.append(_summary_text(self.summary()))
        lines += [f"only in {self.result_source}: {n}" for n in self.only_in_result]
        lines += [f"only in {self.truth_source}: {n}" for n in self.only_in_truth]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def _summary_text(summary: dict[str, Any]) -> str:
    within = summary["all_within_3sigma"]
    verdict = (
        "no sigma to check against"
        if within is None
        else f"all {summary['n_checked']} within 3 sigma"
        if within
        else f"{summary['n_outside_3sigma']} of {summary['n_checked']} outside 3 sigma"
    )
    if summary["max_translation_error_m"] is None:
        return verdict
    return (
        f"{verdict}; max translation error {summary['max_translation_error_m'] * 1e3:.3f} mm, "
        f"max rotation error {math.degrees(summary['max_rotation_error_rad']):.4f} deg"
    )


@dataclass(frozen=True)
class _Side:
    """One input of a comparison: its values and, for a result.json, sigmas and verdicts by label."""

    source: str
    calibration: Calibration
    sigma: dict[str, float]
    verdict: dict[str, str]


def _load_side(path: Path | str, role: str) -> _Side:
    p = Path(path)
    if p.is_dir():
        found = [p / n for n in ("result.json", "calibration.yaml") if (p / n).is_file()]
        if not found:
            raise CalibtoolError(
                f"{role} directory {p} has no result.json or calibration.yaml; "
                "pass a run directory of `calibtool solve`"
            )
        p = found[0]
    if not p.is_file():
        raise CalibtoolError(
            f"{role} file {p} not found; pass a result.json, calibration.yaml or LOG.truth.yaml"
        )
    if p.suffix == ".json":
        result = load_result(p)
        sigma = {q.label: q.sigma for q in result.parameters() if q.sigma is not None}
        verdict = {q.label: q.verdict.value for q in result.parameters() if q.verdict is not None}
        return _Side(str(p), result.to_calibration(), sigma, verdict)
    if p.suffix in (".yaml", ".yml"):
        return _Side(str(p), load_calibration(p), {}, {})
    raise CalibtoolError(
        f"{role} file {p} has suffix '{p.suffix}'; "
        "expected .json (result.json) or .yaml (calibration.yaml, LOG.truth.yaml)"
    )


def _param(side: _Side, owner: str, name: str, estimate: float, truth: float) -> ParamComparison:
    unit = param_unit(name)
    estimate, truth = float(estimate), float(truth)
    error = estimate - truth
    if name in ANGLE_PARAMS:
        error = wrap_angle_rad(error)
    sigma = side.sigma.get(f"{owner}.{name}")
    verdict = side.verdict.get(f"{owner}.{name}")
    held = verdict == "not_estimated"  # held at the guess: its sigma is the hold's, not checked
    within = None if sigma is None or held else bool(abs(error) <= 3.0 * sigma)
    return ParamComparison(owner, name, unit, estimate, truth, error, sigma, within, verdict)


def _compare_sensors(
    est: _Side, truth: Calibration, names: list[str]
) -> tuple[list[ParamComparison], list[SensorComparison], list[str]]:
    params, sensors, notes = [], [], []
    for name in names:
        e, t = est.calibration.sensors[name], truth.sensors[name]
        if (e.parent_frame, e.frame_id) != (t.parent_frame, t.frame_id):
            notes.append(
                f"{name}: frames differ ({e.parent_frame} -> {e.frame_id} against "
                f"{t.parent_frame} -> {t.frame_id}); compared as given"
            )
        pairs = zip(PARAM_NAMES_6DOF, vec6_from_T(e.T_base_sensor), vec6_from_T(t.T_base_sensor), strict=True)
        params += [_param(est, name, p, a, b) for p, a, b in pairs]
        if e.time_offset_s is not None and t.time_offset_s is not None:
            params.append(_param(est, name, "time_offset_s", e.time_offset_s, t.time_offset_s))
        dt, dr = pose_error(e.T_base_sensor, t.T_base_sensor)
        sensors.append(SensorComparison(name, dt, dr))
        held = [p for p in PARAM_NAMES_6DOF if est.verdict.get(f"{name}.{p}") == "not_estimated"]
        if held:
            notes.append(
                f"{name}: {', '.join(held)} not estimated (held at the guess); its whole-pose error "
                "includes their guess's error"
            )
    return params, sensors, notes


def _compare_odometry(est: _Side, truth: Calibration) -> tuple[list[ParamComparison], str | None, list[str]]:
    """Odometry rows in the result's model, the model compared in (None: not compared), and notes."""
    mine = est.calibration.odometry
    if mine is None:
        return (
            [],
            None,
            ["the result has no odometry estimate; odometry not compared"] if truth.odometry else [],
        )
    ref = truth.odometry_in(mine.model)
    if ref is None:
        have = truth.odometry.model if truth.odometry else "none"
        note = f"odometry not compared: the result's model is {mine.model}, the truth has {have} "
        return [], None, [note + f"and no equivalent in {mine.model}"]
    notes = (
        [] if truth.odometry is ref else [f"odometry compared through the truth's equivalent in {mine.model}"]
    )
    notes += [f"odometry.{k}: not in the truth; not compared" for k in mine.params if k not in ref.params]
    params = [_param(est, "odometry", k, v, ref.params[k]) for k, v in mine.params.items() if k in ref.params]
    return params, mine.model, notes


def compare(result_path: Path | str, truth_path: Path | str) -> Comparison:
    """Compare a calibration with a reference, parameter by parameter and sensor by sensor.

    Raises :class:`CalibtoolError` (one line) on a missing or malformed file or no common sensor.
    """
    est = _load_side(result_path, "result")
    ref = _load_side(truth_path, "truth")
    truth = ref.calibration
    names = [n for n in est.calibration.sensors if n in truth.sensors]
    if not names:
        raise CalibtoolError(
            f"no sensor in common: {est.source} has {sorted(est.calibration.sensors) or 'none'}, "
            f"{ref.source} has {sorted(truth.sensors) or 'none'}; "
            "compare files of the same robot and sensor names"
        )
    params, sensors, notes = _compare_sensors(est, truth, names)
    odom_params, odom_model, odom_notes = _compare_odometry(est, truth)
    if est.calibration.base_frame != truth.base_frame:
        notes.insert(0, f"base frames differ: {est.calibration.base_frame} against {truth.base_frame}")
    return Comparison(
        result_source=est.source,
        truth_source=ref.source,
        params=tuple(params + odom_params),
        sensors=tuple(sensors),
        only_in_result=tuple(n for n in est.calibration.sensors if n not in truth.sensors),
        only_in_truth=tuple(n for n in truth.sensors if n not in est.calibration.sensors),
        odometry_model=odom_model,
        notes=tuple(notes + odom_notes),
    )
