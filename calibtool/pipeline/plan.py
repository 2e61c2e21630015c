"""``plan-next``: the next best drive from a solved run directory (belief, map, config), as PLAN.yaml.

The planner reads only the run directory: ``belief.npz`` (``planning.belief``), ``result.json``'s
status and ``config.yaml`` (the solve's effective configuration: the front end's and solver's
settings the predicted measurements must share). The ``planning`` section comes from ``--config``
when given, else from the run's config; command-line options override it.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig, load_config
from calibtool.errors import ConfigError, PlanningError
from calibtool.planning import transit
from calibtool.planning.belief import Belief, load_belief
from calibtool.planning.candidates import (
    Rollout,
    limits_spec,
    primitive_library,
    rollout,
    schedule_rows,
)
from calibtool.planning.grid import OccupancyGrid, clear_samples, clearance_map, close_ray_gaps
from calibtool.planning.plan_file import (
    SCHEMA_VERSION,
    Bottleneck,
    OdometrySigma,
    PlanFile,
    PlanStart,
    PlanStep,
    SensorSigma,
    SigmaSet,
)
from calibtool.planning.predict import DrivePath, DriveState, MeasurementModel, extend
from calibtool.planning.search import Candidate, ExtendMany, SearchResult, normalized_sigma, search
from calibtool.planning.settings import COST_NAMES, PlanningConfig

ROLLOUT_DT_S = 0.05
"""Sampling of candidate paths for prediction and collision checks."""
START_ZONE_M = 0.5
"""Within this distance of the start a plan may keep the (smaller) clearance the robot stopped with."""


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    """A plan with what made it: the search, the grid, the full rollout (None when nothing to drive)."""

    plan: PlanFile
    search: SearchResult
    grid: OccupancyGrid
    rollout: Rollout | None
    belief: Belief
    time_s: float
    candidates: int


def _run_status(run_dir: Path) -> str:
    path = run_dir / "result.json"
    try:
        return str(json.loads(path.read_text(encoding="utf-8"))["status"])
    except (OSError, ValueError, KeyError) as err:
        raise PlanningError(
            f"{path} is missing or unreadable ({err}); pass the --out directory of a `calibtool solve`"
        ) from err


def planning_config(run_dir: Path, config: Path | None) -> tuple[CalibConfig, PlanningConfig]:
    """The run's effective config, and the planning section (from ``config`` when given)."""
    run_cfg_path = run_dir / "config.yaml"
    if not run_cfg_path.is_file():
        raise PlanningError(f"{run_dir} has no config.yaml; pass the --out directory of a `calibtool solve`")
    try:
        run_cfg = load_config(run_cfg_path)
    except ConfigError as err:
        raise PlanningError(f"{run_cfg_path} does not match this calibtool ({err})") from err
    planning = load_config(config).planning if config is not None else run_cfg.planning
    return run_cfg, planning


def plan_next(
    run_dir: Path | str,
    *,
    config: Path | None = None,
    horizon: int | None = None,
    budget_s: float | None = None,
    cost: str | None = None,
    jobs: int = 1,
    progress: Callable[[float, str], None] | None = None,
) -> PlanOutcome:
    """Plan the next drive from ``run_dir``; raises :class:`PlanningError` (one line) when it cannot."""
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PlanningError(
            f"run directory {run_dir} not found; pass the --out directory of a `calibtool solve`"
        )
    status = _run_status(run_dir)
    if status == "failed":
        raise PlanningError(
            f"the solve in {run_dir} failed: there is no calibration to plan from; "
            "fix what its result.json notes say and solve again"
        )
    cfg, pc = planning_config(run_dir, config)
    updates = {
        k: v for k, v in (("horizon", horizon), ("budget_s", budget_s), ("cost", cost)) if v is not None
    }
    if "cost" in updates and updates["cost"] not in COST_NAMES:
        raise PlanningError(f"unknown cost {updates['cost']!r}; use one of {', '.join(COST_NAMES)}")
    if "horizon" in updates and not 1 <= int(updates["horizon"]) <= 6:
        raise PlanningError(f"--horizon must be 1 to 6 primitives, got {updates['horizon']}")
    if "budget_s" in updates and not float(updates["budget_s"]) > 0:
        raise PlanningError(f"--budget-s must be > 0 s, got {updates['budget_s']}")
    pc = PlanningConfig.model_validate({**pc.model_dump(), **updates})
    belief = load_belief(run_dir)
    log = belief.logs[-1]
    grid = close_ray_gaps(
        OccupancyGrid(
            np.asarray(log.grid.origin_xy_m, float),
            float(log.grid.resolution_m),
            log.grid.cells,
            log.grid.top_z_m,
        )
    )
    clearance = clearance_map(grid)
    T_start = np.asarray(log.T_odom_last, float)
    start_xy = T_start[:2, 3]
    need = pc.footprint_radius_m + pc.clearance_m
    start_clear = _clearance_at(grid, clearance, start_xy)
    if start_clear < pc.footprint_radius_m:
        raise PlanningError(
            f"the robot stopped at ({start_xy[0]:.2f}, {start_xy[1]:.2f}) m in {log.name}'s odom frame with "
            f"{max(start_clear, 0.0):.2f} m of mapped free space around it; its footprint needs "
            f"{pc.footprint_radius_m:.2f} m (planning.footprint_radius_m) and plans keep {need:.2f} m: drive "
            "into open, mapped space and solve again, or lower the footprint if it is smaller"
        )
    # where the robot stands closer than the clearance (it stopped there), a plan may leave at the
    # clearance it has; beyond START_ZONE_M from the start it keeps the full clearance
    start_margin = min(pc.clearance_m, max(start_clear - pc.footprint_radius_m - 1e-6, 0.0))
    library = primitive_library(pc.limits)
    local = {p.label: rollout((0.0, 0.0), 0.0, p.motion_items(), pc.limits, ROLLOUT_DT_S) for p in library}
    fits = [p for p in library if local[p.label].duration_s <= pc.budget_s]
    if not fits:
        shortest = min(r.duration_s for r in local.values())
        raise PlanningError(
            f"no primitive fits in budget_s {pc.budget_s:g} s under these limits (the shortest takes "
            f"{shortest:.1f} s); raise planning.budget_s or the limits"
        )
    if progress:
        progress(0.05, "calibrating the measurement model")
    model = MeasurementModel.of(belief, cfg)
    counter = [0]
    goal_list = transit.goals(belief, start_xy, pc.transits)

    def placed(T_end: NDArray[np.float64], r: Rollout) -> DrivePath | None:
        """Rollout ``r`` (from the origin, heading +x) driven from ``T_end`` in odom, or None when
        it does not keep the footprint clear (the clearance, or the start's own where it stopped)."""
        c, s = T_end[0, 0], T_end[1, 0]
        xy = r.xy_m @ np.array([[c, s], [-s, c]]) + T_end[:2, 3]
        near = np.hypot(*(xy - start_xy).T) < START_ZONE_M
        if not clear_samples(grid, xy[~near], pc.footprint_radius_m, pc.clearance_m, clearance).all():
            return None
        if not clear_samples(grid, xy[near], pc.footprint_radius_m, start_margin, clearance).all():
            return None
        return DrivePath(r.t_s, xy, r.yaw_rad + float(np.arctan2(s, c)))

    def expand(T_end: NDArray[np.float64], t_done: float) -> list[Candidate]:
        out = []
        for p in fits:
            r = local[p.label]
            path = placed(T_end, r)
            if path is None:
                continue
            counter[0] += 1
            out.append(Candidate(p.label, p.items, path, r.distance_m))
        if progress:
            progress(
                min(0.95, 0.1 + 0.85 * counter[0] / max(len(fits) * pc.horizon * pc.beam_width, 1)), "search"
            )
        return out

    def explore(T_end: NDArray[np.float64]) -> list[Candidate]:
        """Transits from ``T_end`` to the goals (:mod:`calibtool.planning.transit`), collision-free."""
        out = []
        c, s = T_end[0, 0], T_end[1, 0]
        for g in goal_list:
            goal_local = np.array([[c, s], [-s, c]]) @ (g.xy_m - T_end[:2, 3])
            items = transit.transit_items(np.zeros(2), 0.0, goal_local)
            r = rollout((0.0, 0.0), 0.0, items, pc.limits, ROLLOUT_DT_S)
            path = None if r.duration_s > pc.budget_s else placed(T_end, r)
            if path is None:
                continue
            label = f"transit {r.distance_m:.1f} m to ({g.xy_m[0]:.1f}, {g.xy_m[1]:.1f}) m"
            counter[0] += 1
            out.append(Candidate(label, tuple(items), path, r.distance_m, explore=True))
        return out

    with _extender(model, jobs) as extend_many:
        result = search(
            model,
            expand,
            cost=pc.cost,
            horizon=pc.horizon,
            beam_width=pc.beam_width,
            budget_s=pc.budget_s,
            time_weight_per_s=pc.time_weight_per_s,
            overhead_s=pc.overhead_s,
            extend_many=extend_many,
            stop_sigma_ratio=pc.stop_sigma_ratio,
            explore=explore if goal_list else None,
        )
    plan, ro = _plan_file(belief, pc, result, T_start, log.name)
    return PlanOutcome(plan, result, grid, ro, belief, time.perf_counter() - t0, counter[0])


_WORKER_MODEL: list[MeasurementModel] = []


def _init_worker(model: MeasurementModel) -> None:
    _WORKER_MODEL[:] = [model]


def _extend_task(pair: tuple[DriveState, DrivePath]) -> DriveState:
    return extend(_WORKER_MODEL[0], pair[0], pair[1])


@contextlib.contextmanager
def _extender(model: MeasurementModel, jobs: int) -> Iterator[ExtendMany | None]:
    """Children evaluated in ``jobs`` forked processes sharing the model (None: in this one)."""
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        yield None
        return
    with multiprocessing.get_context("fork").Pool(jobs, _init_worker, (model,)) as pool:

        def many(pairs: list[tuple[DriveState, DrivePath]]) -> list[DriveState]:
            # one task at a time, the longest drives first: no worker idles at the end of a depth
            # behind a long chunk of tasks (a task's transfer costs far less than its work)
            order = sorted(range(len(pairs)), key=lambda i: -float(pairs[i][1].t_s[-1]))
            done = pool.map(_extend_task, [pairs[i] for i in order], chunksize=1)
            at = {i: k for k, i in enumerate(order)}
            return [done[at[i]] for i in range(len(pairs))]

        yield many


def _clearance_at(grid: OccupancyGrid, clearance: NDArray[np.float64], xy: NDArray[np.float64]) -> float:
    """Free space (m) around ``xy`` by the grid's clearance map (a lower bound; 0 off the grid)."""
    idx = grid.cell_index(xy[None])
    if not grid.contains(idx)[0]:
        return 0.0
    i, j = idx[0]
    return float(clearance[i, j] - np.hypot(*(xy - grid.cell_centers_xy(idx)[0])))


def _sigma_set(belief: Belief, sigma: NDArray[np.float64]) -> SigmaSet:
    sensors: dict[str, dict[str, float]] = {}
    odo: dict[str, float] = {}
    for label, v in zip(belief.param_labels, sigma, strict=True):
        group, name = label.split(".", 1)
        if group == "odometry":
            odo[name] = float(v)
        else:
            sensors.setdefault(group, {})[name] = float(v)
    return SigmaSet(
        sensors={k: SensorSigma(sigma=v) for k, v in sensors.items()},
        odometry=OdometrySigma(sigma=odo) if odo else None,
    )


def _labels(belief: Belief, sigma: NDArray[np.float64]) -> dict[str, float]:
    return {k: float(v) for k, v in zip(belief.param_labels, sigma, strict=True)}


def _bottleneck(belief: Belief, result: SearchResult) -> Bottleneck | None:
    """The parameter furthest from its tolerance after the plan, and what the world lacks for it."""
    r = normalized_sigma(np.diag(result.best.sigma_user**2), belief.tolerances)
    r = np.where(belief.estimated, r, 0.0)
    k = int(np.argmax(r))
    if r[k] <= 1.0:
        return None
    label = belief.param_labels[k]
    group, name = label.split(".", 1)
    now = result.root.sigma_user[k] / belief.tolerances[k]
    seen = {s for node in result.nodes for (s, _) in node.state.seen}
    if group != "odometry" and group not in seen:
        s = belief.sensors[belief.sensor_index(group)]
        reason = (
            f"no drive within reach lets {group} see a mapped plane within {s.range_m[1]:.1f} m "
            "(its range) and its field of view"
        )
    elif label == "odometry.linear_scale":
        reason = (
            "distance driven shows only against mapped planes facing the direction of travel within "
            f"the sensors' range; the reachable drives leave it at {r[k]:.1f} tolerances (now {now:.1f})"
        )
    elif group == "odometry":
        reason = (
            "it shows in turns and curves against mapped planes; the reachable drives within the budget "
            f"leave it at {r[k]:.1f} tolerances (now {now:.1f})"
        )
    elif name == "time_offset_s":
        reason = (
            "its clock offset shows only while the robot turns or changes speed in view of planes; "
            f"the reachable drives leave it at {r[k]:.1f} tolerances (now {now:.1f})"
        )
    else:
        reason = (
            f"the reachable drives within the budget leave it at {r[k]:.1f} tolerances (now {now:.1f}): "
            "the mapped planes around the robot do not constrain it further"
        )
    return Bottleneck(parameter=label, reason=reason)


def _plan_file(
    belief: Belief,
    pc: PlanningConfig,
    result: SearchResult,
    T_start: NDArray[np.float64],
    log_name: str,
) -> tuple[PlanFile, Rollout | None]:
    yaw = float(np.arctan2(T_start[1, 0], T_start[0, 0]))
    start = PlanStart(log=log_name, xy_m=(float(T_start[0, 3]), float(T_start[1, 3])), yaw_rad=yaw)
    tolerances = _labels(belief, belief.tolerances)
    current = _sigma_set(belief, result.root.sigma_user)
    best = result.best
    lim = limits_spec(pc.limits)
    common: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "start": start,
        "limits": lim,
        "current": current,
        "cost": pc.cost,
        "tolerances": tolerances,
    }
    if result.status != "plan":
        plan = PlanFile(
            status=result.status,  # type: ignore[arg-type]
            bottleneck=_bottleneck(belief, result) if result.status == "no_gain" else None,
            primitives=[],
            schedule=[],
            duration_s=0.0,
            distance_m=0.0,
            steps=[],
            predicted=current,
            **common,
        )
        return plan, None
    items = [dict(i) for i in best.items]
    ro = rollout(start.xy_m, yaw, items, pc.limits, 0.01)
    rows = schedule_rows(ro)
    # each chosen primitive ends where its last item ends
    last_item = np.cumsum(best.n_items) - 1
    ends = [float(ro.primitive_end_s[i]) for i in last_item]
    ends[-1] = ro.duration_s
    steps = [
        PlanStep(primitive=lab, end_s=e, sigma=_labels(belief, sig))
        for (lab, _, sig), e in zip(best.steps, ends, strict=True)
    ]
    plan = PlanFile(
        status="plan",
        bottleneck=_bottleneck(belief, result),
        primitives=items,
        schedule=[tuple(r) for r in rows],  # type: ignore[misc]
        duration_s=ro.duration_s,
        distance_m=ro.distance_m,
        steps=steps,
        predicted=_sigma_set(belief, best.sigma_user),
        **common,
    )
    return plan, ro


def _plane_segments(belief: Belief, landmarks: set[int]) -> list[NDArray[np.float64]]:
    """(2, 2) top-down segments of the seen parts of the (non-floor) planes ``landmarks``."""
    log = belief.logs[-1]
    out = []
    for k, j in enumerate(log.landmark_ids):
        if int(j) not in landmarks or log.landmark_is_floor[k] or abs(log.landmark_coeffs[k, 2]) > 0.7:
            continue
        xy = log.extent_xyz[log.extent_landmark == j][:, :2].astype(float)
        if len(xy) < 2:
            continue
        along = np.array([-log.landmark_coeffs[k, 1], log.landmark_coeffs[k, 0]])
        along /= max(float(np.linalg.norm(along)), 1e-9)
        s = (xy - xy.mean(axis=0)) @ along
        out.append(np.array([xy.mean(axis=0) + s.min() * along, xy.mean(axis=0) + s.max() * along]))
    return out


def write_plan_png(outcome: PlanOutcome, path: Path) -> Path:
    """``plan.png``: the map with the path and the planes it will see; sigma now and after."""
    from calibtool.planning.plot import plot_plan

    plan = outcome.plan
    seen = {j for _, j in outcome.search.best.state.seen}
    return plot_plan(
        path,
        outcome.grid,
        outcome.rollout,
        _plane_segments(outcome.belief, seen),
        plan.start,
        plan.current.labels(),
        plan.predicted.labels(),
        plan.tolerances,
    )
