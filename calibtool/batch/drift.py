"""Fleet drift: per robot, each parameter's history, and what to do about it (pure Python, no I/O).

The rule (docs/batch.md), per robot, over its recordings ordered by ``recorded``:

* ``failed``: the robot's latest job gave no usable result (an error, or a solve that failed).
* the *current* calibration is the latest recording with a result (ok or degenerate); the
  *reference* is the last ``ok`` one recorded before it. For every parameter both determined
  (finite sigma), ``change = current - reference`` (angles wrapped) and the combined sigma
  ``sqrt(sigma_current^2 + sigma_reference^2)``. ``re-calibrate`` when ``|change| > tolerance``
  **and** ``|change| > noise_sigmas * combined sigma`` (3 by default): the parameter moved further
  than it may, and further than the two solves' noise explains.
* ``record a better drive``: the current calibration is degenerate: per parameter whose verdict
  is not ``observable``; ``calibtool plan-next`` on its run directory plans the drive.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from calibtool.geometry import wrap_angle_rad

NOISE_SIGMAS = 3.0
RESULT_STATUSES = ("ok", "degenerate")
ANGLE_NAMES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Sample:
    """One parameter of one calibration: SI value and sigma (None: not estimated), verdict,
    tolerance (the sigma target of the solve's config, SI; None: none known) and unit."""

    value: float
    sigma: float | None
    verdict: str | None
    tolerance: float | None
    unit: str


@dataclass(frozen=True)
class Recording:
    """One job of the fleet: its robot, recording time, outcome and, with a result, its parameters
    by label (``<sensor>.<param>``, ``odometry.<param>``)."""

    job: str
    robot: str
    recorded: datetime
    status: str
    reason: str = ""
    run: str | None = None
    params: Mapping[str, Sample] = field(default_factory=dict)


def _is_angle(label: str) -> bool:
    owner, _, name = label.rpartition(".")
    return owner != "odometry" and name in ANGLE_NAMES


def _flag(flag: str, parameter: str | None, since: datetime, **extra: Any) -> dict[str, Any]:
    return {
        "flag": flag,
        "parameter": parameter,
        "change": extra.pop("change", None),
        "sigma": extra.pop("sigma", None),
        "since": since.isoformat(timespec="seconds"),
        **extra,
    }


def robot_flags(
    recs: list[Recording], noise_sigmas: float = NOISE_SIGMAS
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The flags of one robot's recordings (sorted by time) and the comparison they came from."""
    flags: list[dict[str, Any]] = []
    latest = recs[-1]
    if latest.status not in RESULT_STATUSES:
        flags.append(_flag("failed", None, latest.recorded, job=latest.job, reason=latest.reason))
    with_result = [r for r in recs if r.status in RESULT_STATUSES]
    if not with_result:
        return flags, {"current": None, "reference": None, "changes": {}}
    current = with_result[-1]
    if current.status == "degenerate" and current is latest:
        for label, s in current.params.items():
            if s.verdict not in (None, "observable"):
                flags.append(
                    _flag(
                        "record a better drive",
                        label,
                        current.recorded,
                        job=current.job,
                        verdict=s.verdict,
                        hint=f"calibtool plan-next {current.run or current.job} --out PLAN.yaml",
                    )
                )
    earlier_ok = [r for r in with_result[:-1] if r.status == "ok" and r.recorded <= current.recorded]
    reference = earlier_ok[-1] if earlier_ok else None
    changes: dict[str, dict[str, float]] = {}
    if reference is not None:
        for label, s in current.params.items():
            r = reference.params.get(label)
            if r is None or s.sigma is None or r.sigma is None:
                continue
            change = s.value - r.value
            if _is_angle(label):
                change = float(wrap_angle_rad(change))
            combined = math.hypot(s.sigma, r.sigma)
            changes[label] = {"change": change, "sigma": combined}
            tol = s.tolerance if s.tolerance is not None else r.tolerance
            if tol is not None and abs(change) > tol and abs(change) > noise_sigmas * combined:
                flags.append(
                    _flag(
                        "re-calibrate",
                        label,
                        reference.recorded,
                        change=change,
                        sigma=combined,
                        tolerance=tol,
                        job=current.job,
                        reference_job=reference.job,
                    )
                )
    comparison = {
        "current": current.job,
        "reference": None if reference is None else reference.job,
        "changes": changes,
    }
    return flags, comparison


HISTORY_KEYS = ("recorded", "job", "status", "value", "sigma")


def _history(recs: list[Recording]) -> dict[str, dict[str, Any]]:
    """Per parameter: unit, tolerance and ``history``, parallel lists over the recordings that
    have it (``recorded``, ``job``, ``status``, ``value``, ``sigma``), in time order."""
    out: dict[str, dict[str, Any]] = {}
    for r in recs:
        when = r.recorded.isoformat(timespec="seconds")
        for label, s in r.params.items():
            entry = out.get(label)
            if entry is None:
                hist: dict[str, list[Any]] = {k: [] for k in HISTORY_KEYS}
                entry = out[label] = {"unit": s.unit, "tolerance": s.tolerance, "history": hist}
            h = entry["history"]
            h["recorded"].append(when)
            h["job"].append(r.job)
            h["status"].append(r.status)
            h["value"].append(s.value)
            h["sigma"].append(s.sigma)
    return out


def fleet_report(recordings: Iterable[Recording], noise_sigmas: float = NOISE_SIGMAS) -> dict[str, Any]:
    """``fleet.json``: per robot its recordings, flags, latest comparison and parameter histories."""
    by_robot: dict[str, list[Recording]] = {}
    for r in recordings:
        by_robot.setdefault(r.robot, []).append(r)
    robots: dict[str, Any] = {}
    for robot in sorted(by_robot):
        recs = sorted(by_robot[robot], key=lambda r: r.recorded)  # stable: manifest order on ties
        flags, comparison = robot_flags(recs, noise_sigmas)
        robots[robot] = {
            "recordings": len(recs),
            "latest": {
                "job": recs[-1].job,
                "recorded": recs[-1].recorded.isoformat(timespec="seconds"),
                "status": recs[-1].status,
            },
            "flags": flags,
            "comparison": comparison,
            "parameters": _history(recs),
        }
    return {
        "schema_version": 1,
        "rule": {
            "re-calibrate": "|change| > tolerance and |change| > noise_sigmas * combined sigma, "
            "change = current - last ok calibration before it",
            "noise_sigmas": noise_sigmas,
            "record a better drive": "the current calibration is degenerate (parameters not observable)",
            "failed": "the latest job gave no result or a failed solve",
        },
        "robots": robots,
        "flagged": sorted(k for k, v in robots.items() if v["flags"]),
    }
