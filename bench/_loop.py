"""Pieces of ``bench_planning.py`` that need no solve: poses, tolerances, judging, motion chunks,
and the lock-step rounds its cells run in.

Not a benchmark itself. Everything here is deterministic given its inputs (random chunks take a
seeded ``numpy`` generator) and is tested in ``tests/test_bench_planning.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from calibtool.errors import SimulationError
from calibtool.planning.settings import PlanningConfig
from calibtool.sim.loading import load_motion
from calibtool.sim.motion import motion_duration_s, plan_trajectory
from calibtool.sim.specs import StartPose
from calibtool.sim.world import World

#: time step of the collision check along a motion, s (the simulator's own check uses 50 ms too)
PATH_CHECK_STEP_S = 0.05
#: shrink factors tried, largest first, when a fixed recipe does not fit where the robot stands
RECIPE_SCALES: tuple[float, ...] = (1.0, 0.8, 0.6, 0.45, 0.3, 0.2)
#: primitive keys whose values are lengths (scaled) or signed amounts (negated by a mirror)
_LENGTH_KEYS = ("distance_m", "radius_m")
_SIGNED_KEYS = ("distance_m", "angle_rad")


# ------------------------------------------------------------------------------------------ poses
def end_pose_in_odom(tum_path: Path) -> tuple[float, float, float]:
    """(x m, y m, yaw rad) of base_link in odom at the last row of a TUM trajectory."""
    rows = [ln.split() for ln in tum_path.read_text(encoding="utf-8").splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("#")]
    if not rows or len(rows[-1]) != 8:
        raise ValueError(f"{tum_path}: expected TUM rows 't x y z qx qy qz qw', found {rows[-1:]!r}")
    _, x, y, _, qx, qy, qz, qw = (float(v) for v in rows[-1])
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return x, y, yaw


def compose(start: StartPose, xy_yaw_in_odom: tuple[float, float, float]) -> StartPose:
    """The world pose of a base_link pose given in the odom frame of a log that started at ``start``."""
    x, y, yaw = xy_yaw_in_odom
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    wx = start.xy_m[0] + c * x - s * y
    wy = start.xy_m[1] + s * x + c * y
    w_yaw = math.atan2(math.sin(start.yaw_rad + yaw), math.cos(start.yaw_rad + yaw))
    return StartPose(xy_m=(wx, wy), yaw_rad=w_yaw)


def path_length_m(tum_path: Path) -> float:
    """Planar distance driven along a TUM trajectory, m."""
    rows = [ln.split() for ln in tum_path.read_text(encoding="utf-8").splitlines()]
    xy = np.array([[float(r[1]), float(r[2])] for r in rows if r and not r[0].startswith("#")])
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0


# ------------------------------------------------------------------------------ tolerances, judging
def _tolerance(owner: str, name: str, tol: dict[str, float], odometry_model: str | None) -> float:
    if owner == "odometry":
        if name == "curvature_radpm":
            return tol["odometry_curvature_radpm"]
        return tol["odometry_scale"] if odometry_model == "twist_scale" else tol["odometry_geometry_m"]
    if name in ("x", "y", "z"):
        return tol["translation_m"]
    if name in ("roll", "pitch", "yaw"):
        return tol["rotation_rad"]
    if name == "time_offset_s":
        return tol["time_offset_s"]
    raise ValueError(
        f"no tolerance for parameter {owner}.{name}; expected x y z roll pitch yaw time_offset_s"
    )


def estimated_sigmas(result: dict[str, Any]) -> dict[str, float | None]:
    """Posterior sigma per estimated parameter label (``<sensor>.<name>``, ``odometry.<name>``).

    Parameters the run did not estimate (verdict ``not_estimated``) are left out; a parameter
    without a sigma (a failed solve) maps to None.
    """
    out: dict[str, float | None] = {}
    owners = [(n, e) for n, e in (result.get("sensors") or {}).items()]
    if result.get("odometry"):
        owners.append(("odometry", result["odometry"]))
    for owner, entry in owners:
        verdicts = entry.get("observable") or {}
        names = entry.get("param_names") or list(verdicts)
        sigma = entry.get("sigma") or {}
        for name in names:
            if verdicts.get(name) == "not_estimated":
                continue
            s = sigma.get(name)
            out[f"{owner}.{name}"] = None if s is None else float(s)
    return out


def tolerances(result: dict[str, Any], labels: Sequence[str]) -> dict[str, float]:
    """Tolerance per label, from the run's effective ``solver.observability.tolerances``."""
    tol = result["effective_config"]["solver"]["observability"]["tolerances"]
    model = (result.get("odometry") or {}).get("model")
    return {lab: _tolerance(*lab.split(".", 1), tol, model) for lab in labels}


@dataclass(frozen=True)
class Verdict:
    """One solve judged against the tolerances: sigma and true error per label, in tolerances."""

    sigma_over_tol: dict[str, float]
    error_over_tol: dict[str, float]

    @property
    def sigmas_met(self) -> bool:
        return bool(self.sigma_over_tol) and all(v <= 1.0 for v in self.sigma_over_tol.values())

    @property
    def errors_met(self) -> bool:
        return bool(self.error_over_tol) and all(v <= 1.0 for v in self.error_over_tol.values())

    @property
    def converged(self) -> bool:
        """Every estimated parameter's sigma and true error within its tolerance."""
        return self.sigmas_met and self.errors_met and set(self.sigma_over_tol) == set(self.error_over_tol)

    def worst(self, which: str) -> tuple[str | None, float]:
        d = self.sigma_over_tol if which == "sigma" else self.error_over_tol
        if not d:
            return None, math.inf
        k = max(d, key=lambda lab: d[lab])
        return k, d[k]


def judge(result: dict[str, Any], errors: dict[str, float]) -> Verdict:
    """Judge a result.json against true errors (label -> estimate - truth, from ``calibtool compare``).

    A parameter without a sigma counts as infinitely far off; an estimated parameter the
    comparison does not cover has an infinite error (the truth could not vouch for it).
    """
    sig = estimated_sigmas(result)
    tol = tolerances(result, list(sig))
    s_ot = {k: (math.inf if s is None else s / tol[k]) for k, s in sig.items()}
    e_ot = {k: (abs(errors[k]) / tol[k] if k in errors else math.inf) for k in sig}
    return Verdict(s_ot, e_ot)


def flat_predicted(plan: dict[str, Any]) -> dict[str, float]:
    """A plan's ``predicted`` sigmas (result.json's sigma layout) as label -> sigma."""
    pred = plan.get("predicted") or {}
    out: dict[str, float] = {}
    for name, entry in (pred.get("sensors") or {}).items():
        for k, v in ((entry or {}).get("sigma", entry) or {}).items():
            if isinstance(v, int | float):
                out[f"{name}.{k}"] = float(v)
    odo = pred.get("odometry") or {}
    for k, v in (odo.get("sigma", odo) or {}).items():
        if isinstance(v, int | float):
            out[f"odometry.{k}"] = float(v)
    return out


# ---------------------------------------------------------------------------------- motion chunks
def limits_doc(cfg: PlanningConfig | None = None) -> dict[str, float]:
    """The motion limits every chunk is driven with: those ``plan-next`` plans with."""
    return (cfg or PlanningConfig()).limits.model_dump()


def motion_doc(name: str, primitives: list[dict[str, Any]], limits: dict[str, float]) -> dict[str, Any]:
    """A motion file's content (configs/sim/README.md) from primitives."""
    return {
        "name": name,
        "description": f"{name} (bench chunk)",
        "limits": dict(limits),
        "primitives": primitives,
    }


def transformed(primitives: list[dict[str, Any]], scale: float, mirror: bool) -> list[dict[str, Any]]:
    """Primitives with every length times ``scale`` and, when ``mirror``, every turn and straight
    reversed (left becomes right, forward becomes backward); arcs keep driving forward."""
    out = []
    for item in primitives:
        ((kind, spec),) = item.items()
        new = dict(spec)
        for k in _LENGTH_KEYS:
            if k in new:
                new[k] = new[k] * scale
        if mirror:
            for k in _SIGNED_KEYS:
                if k in new:
                    new[k] = -new[k]
        out.append({kind: new})
    return out


def world_path(motion: dict[str, Any] | Path, start: StartPose) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) world positions and (K,) times, s, of base_link along a motion from ``start``."""
    spec = load_motion(motion)
    traj = plan_trajectory(spec)
    step_ns = round(PATH_CHECK_STEP_S * 1e9)
    t_ns = np.arange(0, traj.duration_ns + 1, step_ns, dtype=np.int64)
    xyy = traj.sample(t_ns)
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    x = start.xy_m[0] + c * xyy[:, 0] - s * xyy[:, 1]
    y = start.xy_m[1] + s * xyy[:, 0] + c * xyy[:, 1]
    return np.column_stack([x, y]), t_ns * 1e-9


def fits(world: World, motion: dict[str, Any] | Path, start: StartPose, radius_m: float) -> bool:
    """Whether the robot's footprint circle of ``radius_m`` stays clear of every obstacle of the
    TRUE world along the motion from ``start``."""
    xy, t_s = world_path(motion, start)
    try:
        world.check_path(xy, t_s, radius_m)
    except SimulationError:
        return False
    return True


def chunk_duration_s(motion: dict[str, Any] | Path) -> float:
    """Length of the log a motion makes: the program plus the simulator's 0.5 s at rest."""
    from calibtool.pipeline.simulate import load_motion_or_plan

    return motion_duration_s(load_motion_or_plan(motion)) + 0.5


@dataclass(frozen=True)
class Fitted:
    """A recipe chunk that fits: its motion, the scale applied and whether it was mirrored."""

    motion: dict[str, Any]
    scale: float
    mirrored: bool


def fit_recipe(
    world: World,
    name: str,
    primitives: list[dict[str, Any]],
    limits: dict[str, float],
    start: StartPose,
    radius_m: float,
    mirror_allowed: bool = True,
) -> Fitted | None:
    """The recipe at the largest scale of :data:`RECIPE_SCALES` that fits from ``start`` (as is,
    then mirrored), or None when none does."""
    for scale in RECIPE_SCALES:
        for mirror in (False, True) if mirror_allowed else (False,):
            doc = motion_doc(name, transformed(primitives, scale, mirror), limits)
            if fits(world, doc, start, radius_m):
                return Fitted(doc, scale, mirror)
    return None


@dataclass(frozen=True)
class RandomRanges:
    """Ranges of the random primitives (uniform; signs drawn separately)."""

    straight_m: tuple[float, float] = (0.5, 2.0)
    spin_rad: tuple[float, float] = (math.pi / 2, 2 * math.pi)
    arc_radius_m: tuple[float, float] = (0.5, 2.0)
    arc_angle_rad: tuple[float, float] = (math.pi / 4, math.pi)


def random_primitive(rng: np.random.Generator, ranges: RandomRanges) -> dict[str, Any]:
    """One of straight, spin, arc with uniform sizes and random sign."""
    kind = ("straight", "spin", "arc")[int(rng.integers(3))]
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if kind == "straight":
        return {"straight": {"distance_m": sign * float(rng.uniform(*ranges.straight_m))}}
    if kind == "spin":
        return {"spin": {"angle_rad": sign * float(rng.uniform(*ranges.spin_rad))}}
    return {
        "arc": {
            "radius_m": float(rng.uniform(*ranges.arc_radius_m)),
            "angle_rad": sign * float(rng.uniform(*ranges.arc_angle_rad)),
        }
    }


def random_chunk(
    rng: np.random.Generator,
    world: World,
    start: StartPose,
    limits: dict[str, float],
    radius_m: float,
    chunk_s: float,
    attempts: int = 20,
    ranges: RandomRanges | None = None,
) -> tuple[dict[str, Any] | None, int]:
    """Random collision-free primitives from ``start`` until the chunk lasts ``chunk_s``.

    Each drawn primitive is appended only when the whole chunk so far still fits in the true world;
    a colliding draw is rejected and drawn again, up to ``attempts`` times per primitive (the chunk
    then ends early). Returns the motion (None when not even one primitive fits) and the number of
    rejected draws.
    """
    ranges = ranges or RandomRanges()
    prims: list[dict[str, Any]] = []
    rejected = 0
    while not prims or chunk_duration_s(motion_doc("random", prims, limits)) < chunk_s:
        for _ in range(attempts):
            cand = [*prims, random_primitive(rng, ranges)]
            if fits(world, motion_doc("random", cand, limits), start, radius_m):
                prims = cand
                break
            rejected += 1
        else:
            break
    return (motion_doc("random", prims, limits) if prims else None), rejected


# ------------------------------------------------------------------------------------------ rounds
C = TypeVar("C")


@dataclass(frozen=True)
class SolveJob:
    """One solve of a round: its batch job name (its run directory) and every log so far."""

    name: str
    logs: tuple[str, ...]


def lockstep(
    cells: Sequence[C],
    prepare: Callable[[C, int], SolveJob | None],
    solve: Callable[[int, list[SolveJob]], Mapping[str, Any]],
    absorb: Callable[[C, int, Any], None],
    jobs: int = 1,
) -> int:
    """Run ``cells`` in lock-step rounds k = 1, 2, ...; the number of rounds that solved something.

    In round k, ``prepare(cell, k)`` of every still-active cell (``jobs`` threads at once) judges
    where the cell stands, chooses and simulates its next drive and returns its k-th solve, or None
    when the cell stops (it then takes no part in later rounds). ``solve(k, solves)`` solves all of
    them together (one batch; a mapping job name -> what absorb takes), then ``absorb(cell, k,
    entry)`` of each of them (``jobs`` threads) records the outcome, before round k + 1 starts.
    An exception in any call propagates; the cells keep their order in every call.
    """
    active = list(cells)
    k = 1
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        while active:
            asks = list(pool.map(prepare, active, [k] * len(active)))
            pending = [(c, a) for c, a in zip(active, asks, strict=True) if a is not None]
            if not pending:
                break
            names = [a.name for _, a in pending]
            if len(set(names)) != len(names):
                raise ValueError(f"round {k}: job names must be unique, found {sorted(names)}")
            entries = solve(k, [a for _, a in pending])
            active = [c for c, _ in pending]
            list(pool.map(absorb, active, [k] * len(active), [entries[n] for n in names]))
            k += 1
    return k - 1
