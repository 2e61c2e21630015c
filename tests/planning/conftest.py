"""Shared helpers of the planning tests: consistent plan mappings (a drive, and a converged plan)."""

from __future__ import annotations

import copy
import math
from typing import Any

import pytest

from calibtool.planning.candidates import limits_spec, primitive_library, rollout, schedule_rows
from calibtool.planning.settings import PlanningLimits

LIMITS = PlanningLimits()
SIGMA_NOW = {
    "sensors": {
        "kinect": {
            "sigma": {
                "x": 0.02,
                "y": 0.03,
                "z": 0.01,
                "roll": 0.004,
                "pitch": 0.004,
                "yaw": 0.02,
                "time_offset_s": 0.004,
            }
        },
        "re05": {"sigma": {"x": 0.01, "y": 0.01, "z": 0.005, "roll": 0.002, "pitch": 0.002, "yaw": 0.01}},
    },
    "odometry": {"sigma": {"linear_scale": 0.003, "angular_scale": 0.004}},
}


def plan_data(
    labels: tuple[str, ...] = ("spin +90°", "arc r=1.0 m left 90°"),
    start: tuple[float, float, float] = (0, 0, 0),
) -> dict[str, Any]:
    """A consistent plan mapping driving the library primitives ``labels`` from ``start``."""
    lib = {p.label: p for p in primitive_library(LIMITS)}
    items = [it for label in labels for it in lib[label].motion_items()]
    r = rollout(start[:2], start[2], items, LIMITS)
    ends, k = [], 0
    for label in labels:
        k += len(lib[label].items)
        ends.append(r.primitive_end_s[k - 1])
    predicted = copy.deepcopy(SIGMA_NOW)
    predicted["sensors"]["kinect"]["sigma"]["y"] = 0.01
    return {
        "schema_version": 1,
        "status": "plan",
        "bottleneck": {"parameter": "kinect.y", "reason": "yaw coupled with y: drive an arc"},
        "start": {"log": "run1.mcap", "frame": "odom", "xy_m": list(start[:2]), "yaw_rad": start[2]},
        "limits": limits_spec(LIMITS).model_dump(),
        "primitives": items,
        "schedule": schedule_rows(r),
        "duration_s": r.duration_s,
        "distance_m": r.distance_m,
        "steps": [
            {"primitive": label, "end_s": end, "sigma": {"kinect.y": 0.02 - 0.005 * i}}
            for i, (label, end) in enumerate(zip(labels, ends, strict=True))
        ],
        "current": copy.deepcopy(SIGMA_NOW),
        "predicted": predicted,
        "cost": "worst",
        "tolerances": {"kinect.y": 0.01, "kinect.yaw": math.radians(0.5)},
    }


def converged_data() -> dict[str, Any]:
    d = plan_data()
    d.update(status="converged", bottleneck=None, primitives=[], schedule=[], steps=[], duration_s=0.0)
    d.update(distance_m=0.0, predicted=copy.deepcopy(SIGMA_NOW))
    return d


class Plans:
    """Makers of plan mappings for tests (fresh copies on every call)."""

    plan = staticmethod(plan_data)
    converged = staticmethod(converged_data)
    sigma_now = SIGMA_NOW


@pytest.fixture(scope="session")
def plans() -> Plans:
    return Plans()
