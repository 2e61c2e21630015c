"""Transits: drives to a mapped wall that a short-range sensor has not been close to.

The primitive library moves the robot a metre or two. In a large space a depth camera (a few
metres of range) may see nothing but the floor from anywhere that reaches: its lever arm and yaw
stay where the prior holds them, and no local drive changes that. A transit turns towards a goal
in front of a mapped plane (the plane's seen part, standing off it by about half the shortest
sensor range) and drives straight there; the search then continues from the goal with the
ordinary primitives (a spin there sweeps every camera past the plane). Goals come from the
belief's own map only: the planes the solve saw and the occupancy grid it built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.planning.belief import SHORT_RANGE_M, Belief
from calibtool.planning.candidates import Item

MIN_DISTANCE_M = 1.5
"""Goals closer than this to the start are left to the primitives."""
SEPARATION_M = 1.0
"""Goals closer than this to a goal already chosen are the same goal."""
STANDOFF_FRACTION = 0.55
"""Goal distance from the plane, as a fraction of the shortest short-range sensor range."""
STANDOFF_LIMITS_M = (1.0, 3.0)
MAX_TILT_NZ = 0.5
"""Planes with |n_z| above this (floors, ceilings, ramps) give no goal."""


@dataclass(frozen=True)
class Goal:
    """A goal in the last log's odom frame, and the landmark it stands before."""

    xy_m: NDArray[np.float64]
    landmark: int
    distance_m: float


def standoff_m(belief: Belief) -> float | None:
    """How far in front of a plane a goal stands, or None when no sensor is short-range."""
    short = [s.range_m[1] for s in belief.sensors if 0.0 < s.range_m[1] < SHORT_RANGE_M]
    if not short:
        return None
    lo, hi = STANDOFF_LIMITS_M
    return float(np.clip(STANDOFF_FRACTION * min(short), lo, hi))


def goals(belief: Belief, start_xy: NDArray[np.float64], limit: int) -> list[Goal]:
    """Up to ``limit`` goals, nearest first: one in front of each mapped vertical plane's seen part
    (on the side the robot mapped it from), at least MIN_DISTANCE_M from ``start_xy`` and
    SEPARATION_M from each other. Empty when no sensor is short-range or ``limit`` is 0."""
    standoff = standoff_m(belief)
    if standoff is None or limit <= 0:
        return []
    log = belief.logs[-1]
    path_mean = np.asarray(log.path_xy_m, float).mean(axis=0) if len(log.path_xy_m) else start_xy
    out: list[Goal] = []
    for lm, coeffs, floor in zip(log.landmark_ids, log.landmark_coeffs, log.landmark_is_floor, strict=True):
        n = np.asarray(coeffs[:3], float)
        if floor or abs(n[2]) > MAX_TILT_NZ * np.linalg.norm(n):
            continue
        pts = np.asarray(log.extent_xyz[log.extent_landmark == lm], float)
        if len(pts) == 0:
            continue
        c = pts[:, :2].mean(axis=0)
        u = n[:2] / np.linalg.norm(n[:2])
        if np.dot(u, path_mean - c) < 0.0:
            u = -u
        g = c + standoff * u
        d = float(np.hypot(*(g - start_xy)))
        if d >= MIN_DISTANCE_M:
            out.append(Goal(g, int(lm), d))
    out.sort(key=lambda g: g.distance_m)
    chosen: list[Goal] = []
    for g in out:
        if all(np.hypot(*(g.xy_m - h.xy_m)) >= SEPARATION_M for h in chosen):
            chosen.append(g)
        if len(chosen) == limit:
            break
    return chosen


def transit_items(
    start_xy: NDArray[np.float64], start_yaw_rad: float, goal_xy: NDArray[np.float64]
) -> list[Item]:
    """Turn towards ``goal_xy`` and drive straight there, forwards even when backing up would turn
    less. In the hall's closed loop (bench/bench_planning.py, ten seeds) every cell whose transit
    backed up 7.8-7.9 m ended with all three sensors' yaws 0.05-0.15 deg off in the same direction
    (up to 4 sigma; plan-next said converged, the truth was 1.1-1.5 tolerances out), the cells that
    drove there forwards within 0.10 deg. Two causes of that shared yaw, in how a LiDAR is measured
    again, were fixed since; whether a reverse drive adds one of its own was not measured again
    (docs/observability.md, "Known limits"), so a plan does not ask for one."""
    dx, dy = np.asarray(goal_xy, float) - np.asarray(start_xy, float)
    dist = float(math.hypot(dx, dy))
    turn = math.remainder(math.atan2(dy, dx) - start_yaw_rad, math.tau)
    items: list[Item] = []
    if abs(turn) > math.radians(1.0):
        items.append({"spin": {"angle_rad": turn}})
    items.append({"straight": {"distance_m": dist}})
    return items
