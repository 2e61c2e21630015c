"""The planner's motion library: diff-drive primitives, their rollouts and a schedule of the same motion.

The motion profile and its integration are the simulator's (:mod:`calibtool.sim.motion`): a rollout
of some motion-file items from a start pose gives the very poses ``calibtool simulate`` drives for
the same items from the same start, so a plan is predicted on the motion that will be executed.
"""

from __future__ import annotations

import copy
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.planning.settings import PlanningLimits
from calibtool.sim.loading import validate
from calibtool.sim.motion import DT_NS, integrate, primitive_segments
from calibtool.sim.specs import LimitsSpec, MotionSpec

Item = dict[str, dict[str, Any]]
#: relative velocity error (of v_max / w_max) a schedule row may leave out, see :func:`schedule_rows`
SCHEDULE_TOLERANCE = 1e-4
#: default most rows of a schedule
MAX_SCHEDULE_ROWS = 2000


@dataclass(frozen=True)
class Primitive:
    """One choice of the planner: a readable ``label`` and the motion-file ``items`` it expands to
    (one item for a simple primitive, several for a compound one such as a square)."""

    label: str
    items: tuple[Item, ...]

    def motion_items(self) -> list[Item]:
        """Fresh copies of the items, for a motion file or :func:`rollout`."""
        return copy.deepcopy(list(self.items))


def _deg(angle_rad: float) -> str:
    return f"{math.degrees(angle_rad):+.0f}°"


def primitive_library(limits: PlanningLimits | LimitsSpec) -> list[Primitive]:
    """The primitives the planner chooses from, in a fixed order.

    Straights forward and back (0.5, 1, 2 m); spins both ways (90°, 180°, 360°); forward arcs of
    radius 0.5, 1 and 2 m through 90° to the left and to the right (motion files have no backward
    arc); one figure-eight whose radius is the one at which the speed limit meets the turn-rate
    limit (``v_max / w_max``), kept within 0.6-0.9 m and rounded to 5 cm; back-and-forth over 0.5
    and 1 m; and 1 m squares (four straights, each followed by a 90° spin) to the left and right.
    Every entry is feasible under any limits (the profiles slow down to them).
    """
    out: list[Primitive] = []
    for d in (0.5, 1.0, 2.0):
        for sign in (1.0, -1.0):
            out.append(Primitive(f"straight {sign * d:+.1f} m", ({"straight": {"distance_m": sign * d}},)))
    for deg in (90, 180, 360):
        for sign in (1.0, -1.0):
            a = sign * math.radians(deg)
            out.append(Primitive(f"spin {_deg(a)}", ({"spin": {"angle_rad": a}},)))
    for r in (0.5, 1.0, 2.0):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            out.append(
                Primitive(
                    f"arc r={r:.1f} m {side} 90°",
                    ({"arc": {"radius_m": r, "angle_rad": sign * math.pi / 2}},),
                )
            )
    r8 = round(min(0.9, max(0.6, limits.v_max_mps / limits.w_max_radps)) * 20) / 20
    out.append(Primitive(f"figure-eight r={r8:.2f} m", ({"figure_eight": {"radius_m": r8}},)))
    for d in (0.5, 1.0):
        out.append(Primitive(f"back-and-forth {d:.1f} m", ({"back_and_forth": {"distance_m": d}},)))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        side_items: list[Item] = []
        for _ in range(4):
            side_items += [{"straight": {"distance_m": 1.0}}, {"spin": {"angle_rad": sign * math.pi / 2}}]
        out.append(Primitive(f"square 1.0 m {side}", tuple(side_items)))
    return out


@dataclass(frozen=True, eq=False)  # arrays: compare fields with numpy
class Rollout:
    """A driven sequence of items sampled every ``dt_s`` (plus the end), in the odom frame of the start.

    t_s (K,) s from 0; xy_m (K, 2) m; yaw_rad (K,) unwrapped; v_mps, w_radps (K,) the speeds at
    those times (piecewise linear between the simulator's 1 kHz steps); primitive_end_s (one per
    item) the time each item ends; duration_s; distance_m the path length driven (backwards counts);
    limits the limits it was driven under.
    """

    t_s: NDArray[np.float64]
    xy_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    v_mps: NDArray[np.float64]
    w_radps: NDArray[np.float64]
    primitive_end_s: tuple[float, ...]
    duration_s: float
    distance_m: float
    limits: LimitsSpec


def limits_spec(limits: PlanningLimits | LimitsSpec) -> LimitsSpec:
    """The motion file's limits record of the planner's limits (same four keys)."""
    return limits if isinstance(limits, LimitsSpec) else LimitsSpec(**limits.model_dump())


def motion_spec(items: Sequence[Item], limits: PlanningLimits | LimitsSpec, name: str = "plan") -> MotionSpec:
    """The motion program of ``items`` under ``limits`` (raises SimulationError for a bad item)."""
    data = {
        "name": name,
        "limits": limits_spec(limits).model_dump(),
        "primitives": copy.deepcopy(list(items)),
    }
    return validate("motion", data, f"<{name} primitives>")  # type: ignore[no-any-return]


def _node_speeds(mean: NDArray[np.float64], rest_nodes: list[int]) -> NDArray[np.float64]:
    """Speeds at the step boundaries from per-step means; 0 at ``rest_nodes`` (every segment of the
    simulator starts and ends at rest)."""
    padded = np.concatenate([[0.0], mean, [0.0]])
    nodes = 0.5 * (padded[:-1] + padded[1:])
    nodes[rest_nodes] = 0.0
    return nodes


def rollout(
    start_xy_m: Sequence[float] | NDArray[np.float64],
    start_yaw_rad: float,
    items: Sequence[Item],
    limits: PlanningLimits | LimitsSpec,
    dt_s: float = 0.01,
) -> Rollout:
    """Drive ``items`` (motion-file primitives) from the start pose, as ``calibtool simulate`` would.

    The profile is integrated on the simulator's 1 kHz grid (``sim.motion.primitive_segments`` and
    ``integrate``) and sampled every ``dt_s``; the poses equal ``plan_trajectory`` of the same
    motion moved to the start pose. Raises SimulationError for an invalid item, ValueError for
    ``dt_s <= 0`` or no items.
    """
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    if not items:
        raise ValueError("rollout needs at least one item")
    lim = limits_spec(limits)
    dt_fine = DT_NS * 1e-9
    v_parts: list[NDArray[np.float64]] = []
    w_parts: list[NDArray[np.float64]] = []
    ends: list[float] = []
    rest_nodes = [0]
    n_steps = 0
    for item in items:
        segs = primitive_segments(motion_spec([item], lim), dt_fine)
        for seg in segs:
            v_parts.append(seg.v_mps)
            w_parts.append(seg.w_radps)
            n_steps += len(seg.v_mps)
            rest_nodes.append(n_steps)
        ends.append(n_steps * dt_fine)
    v = np.concatenate(v_parts)
    w = np.concatenate(w_parts)
    traj = integrate(v, w, DT_NS)
    duration = n_steps * dt_fine
    t = np.arange(0.0, duration, dt_s)
    if len(t) == 0 or duration - t[-1] > 1e-9:
        t = np.append(t, duration)
    xyy = traj.sample(t * 1e9)
    c, s = math.cos(start_yaw_rad), math.sin(start_yaw_rad)
    x0, y0 = float(start_xy_m[0]), float(start_xy_m[1])
    xy = np.column_stack([x0 + c * xyy[:, 0] - s * xyy[:, 1], y0 + s * xyy[:, 0] + c * xyy[:, 1]])
    t_nodes = traj.stamps_ns * 1e-9
    return Rollout(
        t_s=t,
        xy_m=xy,
        yaw_rad=start_yaw_rad + xyy[:, 2],
        v_mps=np.interp(t, t_nodes, _node_speeds(v, rest_nodes)),
        w_radps=np.interp(t, t_nodes, _node_speeds(w, rest_nodes)),
        primitive_end_s=tuple(ends),
        duration_s=duration,
        distance_m=float(np.sum(np.abs(v)) * dt_fine),
        limits=lim,
    )


def extend(ro: Rollout, items: Sequence[Item], dt_s: float = 0.01) -> Rollout:
    """``ro`` followed by ``items`` driven from its end pose (a beam search grows prefixes this way).

    Every item starts and ends at rest, so this is the rollout of the joined items (to rounding),
    sampled on ``ro``'s times and then every ``dt_s`` from its end. The limits are ``ro``'s.
    """
    tail = rollout(ro.xy_m[-1], float(ro.yaw_rad[-1]), items, ro.limits, dt_s)
    t0 = ro.duration_s
    return Rollout(
        t_s=np.concatenate([ro.t_s, t0 + tail.t_s[1:]]),
        xy_m=np.concatenate([ro.xy_m, tail.xy_m[1:]]),
        yaw_rad=np.concatenate([ro.yaw_rad, tail.yaw_rad[1:]]),
        v_mps=np.concatenate([ro.v_mps, tail.v_mps[1:]]),
        w_radps=np.concatenate([ro.w_radps, tail.w_radps[1:]]),
        primitive_end_s=ro.primitive_end_s + tuple(t0 + e for e in tail.primitive_end_s),
        duration_s=t0 + tail.duration_s,
        distance_m=ro.distance_m + tail.distance_m,
        limits=ro.limits,
    )


def _deviation(t: NDArray[np.float64], sig: NDArray[np.float64], i: int, j: int) -> tuple[float, int]:
    """Largest deviation of the samples i..j from the chord between them, and where."""
    if j - i < 2:
        return 0.0, i
    frac = (t[i + 1 : j] - t[i]) / (t[j] - t[i])
    chord = sig[i] + frac[:, None] * (sig[j] - sig[i])
    dev = np.max(np.abs(sig[i + 1 : j] - chord), axis=1)
    k = int(np.argmax(dev))
    return float(dev[k]), i + 1 + k


def schedule_rows(
    ro: Rollout,
    max_rows: int = MAX_SCHEDULE_ROWS,
    tolerance: float = SCHEDULE_TOLERANCE,
) -> list[list[float]]:
    """The rollout's motion as a piecewise-linear schedule ``[[t_s, v_mps, w_radps], ...]``.

    Rows are the fewest rollout samples whose linear interpolation stays within ``tolerance`` of
    ``v_max`` and ``w_max`` of the sampled speeds (split where the deviation is largest; more than
    ``max_rows`` rows needed is a ValueError); speeds are then clamped so every segment respects the rollout's
    acceleration limits as ``MotionSpec.schedule`` checks them. The primitives' profiles are
    piecewise linear, so the schedule drives the same path to within millimetres (tested: within
    2 cm / 0.5° all along).
    """
    if max_rows < 2:
        raise ValueError(f"max_rows must be at least 2, got {max_rows}")
    lim = ro.limits
    t = ro.t_s
    sig = np.column_stack([ro.v_mps / lim.v_max_mps, ro.w_radps / lim.w_max_radps])
    chosen = {0, len(t) - 1}
    heap: list[tuple[float, int, int, int]] = []

    def push(i: int, j: int) -> None:
        dev, k = _deviation(t, sig, i, j)
        if dev > tolerance:
            heapq.heappush(heap, (-dev, i, j, k))

    push(0, len(t) - 1)
    while heap and len(chosen) < max_rows:
        _, i, j, k = heapq.heappop(heap)
        chosen.add(k)
        push(i, k)
        push(k, j)
    if heap:
        raise ValueError(
            f"the motion needs more than max_rows={max_rows} schedule rows to stay within "
            f"{tolerance} of the speed limits; allow more rows"
        )
    idx = np.array(sorted(chosen))
    rows_t = t[idx]
    rows_v = np.clip(ro.v_mps[idx], -lim.v_max_mps, lim.v_max_mps)
    rows_w = np.clip(ro.w_radps[idx], -lim.w_max_radps, lim.w_max_radps)
    rows_v[0] = rows_w[0] = rows_v[-1] = rows_w[-1] = 0.0
    slack = 1 - 1e-6  # stay inside MotionSpec's check whatever the rounding
    for vals, a_max in ((rows_v, lim.a_max_mps2), (rows_w, lim.alpha_max_radps2)):
        for k in range(1, len(vals)):
            step = a_max * slack * (rows_t[k] - rows_t[k - 1])
            vals[k] = min(max(vals[k], vals[k - 1] - step), vals[k - 1] + step)
        for k in range(len(vals) - 2, -1, -1):  # and back from the rest at the end
            step = a_max * slack * (rows_t[k + 1] - rows_t[k])
            vals[k] = min(max(vals[k], vals[k + 1] - step), vals[k + 1] + step)
    return [[float(a), float(b), float(c)] for a, b, c in zip(rows_t, rows_v, rows_w, strict=True)]
