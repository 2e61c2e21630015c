"""What a run may deploy: the values calibration.yaml, the URDF snippet and the launch file hold.

The rule, by status (docs/formats.md, "Deployable files"):

- ``ok``: every estimated parameter is determined by the data within its tolerance; the files hold
  the estimate.
- ``degenerate``: some parameter is only ``weak`` (see below), or the data do not determine it
  (verdict ``unobservable``, or decided by its prior: ``decided_by_prior``); such a parameter is
  held at its initial guess (the log's ``/tf_static`` or the config's ``initial_guess``; the
  odometry model's starting value), not at wherever it drifted within its prior; the others hold
  the estimate. Each file marks the held parameters.
- ``failed``: nothing is deployable; the run directory has no calibration.yaml, URDF or launch file.

A ``weak`` parameter (determined, but to more than one tolerance) keeps its estimate, the best
value there is, and is marked weak in every file; it makes the status ``degenerate`` (exit 6), never
``ok``. ``result.json`` keeps the solver's estimate and
records all of this under ``deployment``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from calibtool import __version__
from calibtool.geometry import PARAM_NAMES_6DOF, T_from_xyz_rpy, xyz_rpy_from_T
from calibtool.result import (
    CalibrationResult,
    Observability,
    ResultStatus,
    calibration_to_yaml_dict,
    dumps_yaml,
)

DEPLOYABLE_FILES: tuple[str, ...] = (
    "calibration.yaml",
    "sensors.urdf.xacro",
    "static_transforms.launch.py",
)
ODOMETRY = "odometry"
TIME_OFFSET = "time_offset_s"


@dataclass(frozen=True)
class Deployment:
    """The deployable values of a result and how each parameter got there.

    result: the deployable record (the estimate with the held parameters at their initial values),
        None for a failed solve. held / weak: parameter names per owner (sensor name or
        ``odometry``), in parameter order; owners without any are absent. reason: one sentence on
        what the status means for deployment.
    """

    status: ResultStatus
    result: CalibrationResult | None
    held: dict[str, tuple[str, ...]]
    weak: dict[str, tuple[str, ...]]
    reason: str

    @property
    def files(self) -> tuple[str, ...]:
        """The deployable files the run directory holds (none for a failed solve)."""
        return () if self.result is None else DEPLOYABLE_FILES

    def to_json_dict(self) -> dict[str, object]:
        """The ``deployment`` entry of ``result.json``."""
        return {
            "files": list(self.files),
            "held_at_initial_guess": {k: list(v) for k, v in self.held.items()},
            "weak": {k: list(v) for k, v in self.weak.items()},
            "reason": self.reason,
        }


def undetermined(result: CalibrationResult) -> dict[str, tuple[str, ...]]:
    """Per owner, the parameters the data leave undetermined: ``unobservable`` or decided by the prior."""
    by_prior = set(result.decided_by_prior)
    out: dict[str, list[str]] = {}
    for p in result.parameters():
        if p.verdict is Observability.UNOBSERVABLE or p.label in by_prior:
            out.setdefault(p.owner, []).append(p.name)
    return {k: tuple(v) for k, v in out.items()}


def _weak(result: CalibrationResult, held: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    out: dict[str, list[str]] = {}
    for p in result.parameters():
        if p.verdict is Observability.WEAK and p.name not in held.get(p.owner, ()):
            out.setdefault(p.owner, []).append(p.name)
    return {k: tuple(v) for k, v in out.items()}


def _held_values(result: CalibrationResult, held: dict[str, tuple[str, ...]]) -> CalibrationResult:
    """``result`` with every held parameter at its initial value (extrinsics and odometry)."""
    sensors = {}
    for name, s in result.sensors.items():
        names = held.get(name, ())
        if not names:
            sensors[name] = s
            continue
        v, v0 = s.vec6, s.initial_vec6
        mixed = [v0[k] if p in names else v[k] for k, p in enumerate(PARAM_NAMES_6DOF)]
        tau = s.time_offset_initial_s if TIME_OFFSET in names else s.time_offset_s
        sensors[name] = replace(s, T_base_sensor=T_from_xyz_rpy(mixed[:3], mixed[3:]), time_offset_s=tau)
    odometry = result.odometry
    names = held.get(ODOMETRY, ())
    if odometry is not None and names:
        if not odometry.initial_params:
            raise ValueError(
                "odometry parameters must be held at their initial values, but the result records none"
            )
        params = {k: odometry.initial_params[k] if k in names else v for k, v in odometry.params.items()}
        odometry = replace(odometry, params=params)
    return replace(result, sensors=sensors, odometry=odometry)


def plan_deployment(result: CalibrationResult) -> Deployment:
    """The deployable values of ``result`` by the rule of the module docstring."""
    if result.status is ResultStatus.FAILED:
        reason = (
            "failed: the solve did not produce a calibration (see the notes); no deployable files "
            "were written, do not deploy; result.json and report.html say why"
        )
        return Deployment(result.status, None, {}, {}, reason)
    held = undetermined(result)
    weak = _weak(result, held)
    if held:
        reason = (
            f"degenerate: {groups_text(held)} not determined by this data, held at the initial guess "
            "in calibration.yaml, sensors.urdf.xacro and static_transforms.launch.py (the rest is the "
            "estimate); record a log that determines them (see the notes) before trusting them"
        )
    elif result.status is ResultStatus.DEGENERATE and weak:
        reason = (
            "degenerate: every parameter determined by this data, but some only weakly (to more than one "
            "tolerance); the deployable files hold the estimate; record more (calibtool plan-next says "
            "what) before trusting them"
        )
    elif result.status is ResultStatus.DEGENERATE:
        reason = "degenerate (see the notes); the deployable files hold the estimate"
    else:
        reason = (
            "ok: every parameter determined by this data within its tolerance; the deployable files "
            "hold the estimate"
        )
    if weak:
        reason += f"; weak (deployed at the estimate, marked weak): {groups_text(weak)}"
    return Deployment(result.status, _held_values(result, held), held, weak, reason)


def groups_text(groups: dict[str, tuple[str, ...]]) -> str:
    """``kinect x, y; odometry angular_scale``."""
    return "; ".join(f"{owner} {', '.join(names)}" for owner, names in groups.items())


def calibration_yaml_text(dep: Deployment) -> str:
    """``calibration.yaml`` of a deployable plan: the layout of docs/formats.md, plus per sensor and
    for the odometry ``held_at_initial_guess`` and ``weak`` (parameter names) where there are any."""
    if dep.result is None:
        raise ValueError("a failed solve has no calibration.yaml")
    data: dict[str, Any] = calibration_to_yaml_dict(dep.result.to_calibration())
    entries = dict(data["sensors"])
    if "odometry" in data:
        entries[ODOMETRY] = data["odometry"]
    for owner, entry in entries.items():
        for key, groups in (("held_at_initial_guess", dep.held), ("weak", dep.weak)):
            if groups.get(owner):
                entry[key] = list(groups[owner])
    for name, s in dep.result.sensors.items():
        if s.mount_joint[0]:  # the joint the URDF and launch files write, when not the sensor's own
            t, rpy = xyz_rpy_from_T(s.T_joint)
            entries[name]["joint"] = {
                "parent": s.joint[0],
                "child": s.joint[1],
                "translation_m": t.tolist(),
                "rotation_rpy_rad": rpy.tolist(),
                "note": s.joint_note,
            }
    header = [
        f"# calibtool {__version__} calibration (status: {dep.status.value}); layout: docs/formats.md",
    ]
    if dep.held:
        header.append(f"# held at the initial guess, not determined by the data: {groups_text(dep.held)}")
    if dep.weak:
        header.append(
            f"# weak (the estimate, determined to more than one tolerance): {groups_text(dep.weak)}"
        )
    return "\n".join(header) + "\n" + dumps_yaml(data)
