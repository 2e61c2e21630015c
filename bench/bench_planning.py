"""Closed-loop planning benchmark: how much driving until every calibration parameter is known.

Per cell (world, method, seed): simulate a 1 m straight first drive (reduced sensor rates, as
bench_real_conditions.py), solve it zero-config (every log so far together, as `calibtool solve
LOG1 ...`), then repeat: choose the next drive by the method, simulate it FROM THE TRUE POSE WHERE
THE ROBOT STOPPED (the previous log's true trajectory, composed with that log's start pose) in the
same world with the same robot and a new seed, solve all logs again, until converged or out of
driving budget. Converged: every estimated parameter's posterior sigma AND its true error
(`calibtool compare` against the truth) within its tolerance (the run's
`solver.observability.tolerances`).

The cells run in lock-step rounds. Round 0 solves the first drives (one per world and seed, shared
by every method); in round k, every still-active cell's k-th solve is one job of one calibtool batch
(`calibtool.batch.run_batch`, the code path of `calibtool batch`) on a process pool of `--jobs`
workers (`--dask`: a Dask LocalCluster), into WORK/batch/round_<k>/runs/<job>/; then each cell
judges its solve, chooses and simulates its next drive (`--jobs` cells at once), and round k + 1
starts. Rerun with the same `--work DIR` to resume: simulations already done (same motion, seed and
start) and the batch's finished jobs are skipped.

Methods: the fixed recipes `back-and-forth`, `spin`, `figure-eight`, `straight-spin`, `square`
(one chunk of configs/sim/motions/ per iteration; a chunk that would come closer to an obstacle
than the planning footprint plus clearance is shrunk, then mirrored, and the cell stops with
`no_fit` when even the smallest does not fit, or with `stalled`, a failure, when a parameter's
sigma beyond 1.5 tolerances fell by less than 1 % over each of the last two chunks), `random`
(collision-free random straights, spins and arcs, about `--chunk-s` per iteration) and
`plan-next` (`calibtool plan-next RUN --out PLAN.yaml`, the plan simulated as the motion; stops
when the plan says `no_gain`, or `converged` with every true error within tolerance too. When the
plan says `converged` while a true error is still beyond its tolerance, the cell goes on as the
recipes do (the metric is the same for every method), with plan-next asked for every sigma within
half its tolerance (`planning.stop_sigma_ratio` 0.5); the summary counts those early stops).

Usage (from the project root):
    .venv/bin/python bench/bench_planning.py --worlds room,corridor --methods figure-eight,spin,random \\
        --seeds 1 --budget-s 120
    .venv/bin/python bench/bench_planning.py                        # every world and method, 10 seeds
    .venv/bin/python bench/bench_planning.py --seeds 2 --work /tmp/bp  # again after Ctrl-C: resumes
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _loop
from _common import RESULTS_DIR, ROOT, finish, machine, table
from bench_real_conditions import REDUCED

MOTIONS = ROOT / "configs" / "sim" / "motions"
WORLDS = ("room", "corridor", "hall", "sparse_hall")
RECIPES: dict[str, tuple[str, bool]] = {  # method -> (motion file, may be mirrored)
    "back-and-forth": ("chunk_back_and_forth", True),
    "spin": ("spin_in_place", True),
    "figure-eight": ("chunk_figure_eight", False),
    "straight-spin": ("chunk_straight_spin", True),
    "square": ("square", True),
}
PLANNERS = {"plan-next": "worst", "plan-next-det": "det", "plan-next-trace": "trace"}  # method -> --cost
METHODS = (*RECIPES, "random", *PLANNERS)
FIRST_DRIVE = "straight_1m"
SOLVE_RESULT = ("ok", "degenerate", "failed")  # batch statuses with a result.json
RECORDED = datetime(2026, 1, 1)  # the batch's "recorded" of round 0; round k is k minutes later
PREDICTION_BAND = (0.7, 1.4)
STRICT_STOP_RATIO = 0.5
STALL_RATIO, STALL_GAIN = 1.5, 0.01
"""A recipe cell stops as ``stalled`` (a failure) when some parameter's sigma is beyond
STALL_RATIO tolerances and fell by less than STALL_GAIN over each of its last two chunks: more of
the same motion cannot bring it within tolerance (a spin in place never sees the wheels' linear
scale). It saves the budget's worth of solves such a cell would run."""


#: the environment the bench started with: the process pool limits BLAS to one thread in os.environ
#: for its workers; plan-next subprocesses run as before, with the machine's own settings
BASE_ENV = dict(os.environ)


def calibtool(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m calibtool ARGS`` in a fresh process (this checkout first on the path)."""
    env = dict(BASE_ENV)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run([sys.executable, "-m", "calibtool", *args], env=env, capture_output=True, text=True)


@dataclass
class Settings:
    budget_s: float
    chunk_s: float
    radius_m: float
    limits: dict[str, float]
    work: Path
    full: bool = False
    plan_config: Path | None = None
    """``--config`` for plan-next: the planning section with the simulated robot's footprint."""
    strict_plan_config: Path | None = None
    """The same with ``planning.stop_sigma_ratio`` STRICT_STOP_RATIO: asked for a plan after plan-next
    said converged while the truth was not yet within tolerance (see ``_prepare``)."""
    backend: Any = None
    """The entered calibtool.batch backend the rounds' batches run on."""
    cache: Path | None = None
    """The front-end cache every solve shares (``calibtool batch --cache``), None: none."""


@dataclass
class Cell:
    world: str
    method: str
    seed: int
    full: bool = False
    steps: list[dict[str, Any]] = field(default_factory=list)
    stop: str = ""
    wall_s: float = 0.0

    @property
    def tag(self) -> str:
        return f"{self.world}/{self.method}/s{self.seed}{'/full' if self.full else ''}"


def sensors_overrides(full: bool) -> dict[str, Any] | None:
    return None if full else {"sensors": {k: dict(v) for k, v in REDUCED.items()}}


def log_seed(seed: int, k: int) -> int:
    """Seed of the k-th log of a cell: the first drive is the same for every method of a seed."""
    return 1 + 1000 * seed + k


def simulate_chunk(
    world: str,
    motion: dict[str, Any] | Path,
    out: Path,
    seed: int,
    start: Any,
    full: bool,
    force: bool = False,
) -> dict[str, Any]:
    """Simulate one log from a true world pose; its length, distance and true end pose in the world."""
    from calibtool.pipeline.simulate import simulate

    summary = simulate(
        world,
        "jeeves",
        motion,
        out,
        fmt="mcap",
        seed=seed,
        start_pose=start,
        robot_overrides=sensors_overrides(full),
        truth_rate_hz=50.0,
        check_collisions=True,
        force=force,
    )
    tum = summary.trajectory_path
    return {
        "log": str(summary.log_path),
        "truth": str(summary.truth_path),
        "duration_s": summary.duration_s,
        "distance_m": _loop.path_length_m(tum),
        "start_world": [start.xy_m[0], start.xy_m[1], start.yaw_rad],
        "end": _loop.compose(start, _loop.end_pose_in_odom(tum)),
        "sim_wall_s": summary.wall_time_s,
    }


def simulate_cached(
    world: str, motion: dict[str, Any] | Path, out: Path, seed: int, start: Any, full: bool
) -> dict[str, Any]:
    """:func:`simulate_chunk`, or the record of the same simulation done earlier into ``out``.

    The record (``<out>.sim.json``) holds what was simulated (world, the motion as the simulator
    reads it, seed, start pose, sensor rates): a rerun with the same ``--work`` reuses the log
    untouched, so its batch job keeps its input key and is skipped as finished.
    """
    from calibtool.pipeline.simulate import load_motion_or_plan
    from calibtool.sim.specs import StartPose

    key = {
        "world": world,
        "motion": load_motion_or_plan(motion).model_dump(mode="json"),
        "seed": seed,
        "start_world": [start.xy_m[0], start.xy_m[1], start.yaw_rad],
        "full": full,
    }
    record = out.with_name(f"{out.name}.sim.json")
    try:
        done = json.loads(record.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        done = None
    if isinstance(done, dict) and done.get("key") == key and Path(done["sim"]["log"]).exists():
        sim = done["sim"]
        return dict(sim, end=StartPose(xy_m=tuple(sim["end"][:2]), yaw_rad=sim["end"][2]))
    sim = simulate_chunk(world, motion, out, seed, start, full, force=True)
    end = sim["end"]
    tmp = record.with_name(f".{record.name}.partial")
    tmp.write_text(json.dumps({"key": key, "sim": dict(sim, end=[end.xy_m[0], end.xy_m[1], end.yaw_rad])}))
    os.replace(tmp, record)
    return sim


def solve_round(k: int, solves: list[_loop.SolveJob], s: Settings) -> dict[str, dict[str, Any]]:
    """Round k's solves as one calibtool batch (zero-config, EM on, as `calibtool solve LOG1 ...`)
    into ``<work>/batch/round_<k>/``: its batch.json entries by job name."""
    from calibtool.batch.manifest import Job
    from calibtool.batch.run import run_batch

    jobs = [
        Job(
            j.name,
            j.name,
            RECORDED + timedelta(minutes=k),
            tuple(Path(p) for p in j.logs),
            None,
            None,
            f"round {k}",
        )
        for j in solves
    ]
    out = s.work / "batch" / f"round_{k:02d}"
    summary = run_batch(jobs, out, s.backend, html=False, command=("bench/bench_planning.py",), cache=s.cache)
    c = summary.counts
    print(
        f"round {k}: {c.total} solve(s) on the {s.backend.kind} ({s.backend.workers} workers) in "
        f"{summary.time_s:.0f} s, {c.skipped} done earlier, {c.failed} without a result or failed -> {out}",
        flush=True,
    )
    return {e["name"]: e for e in summary.entries}


def judge_entry(entry: dict[str, Any], truth: str) -> dict[str, Any]:
    """A batch entry's solve (its runs/<job>/result.json) judged against the truth."""
    from calibtool.pipeline.compare import compare

    wall = entry["time_s"]
    if entry["status"] not in SOLVE_RESULT or entry["result"] is None:
        why = entry.get("reason") or entry["status"]
        return {"status": "error", "exit_code": entry["exit_code"], "solve_wall_s": wall, "error": why}
    run = Path(entry["result"]).parent
    result = json.loads((run / "result.json").read_text(encoding="utf-8"))
    cmp = compare(run, Path(truth)).to_dict()
    errors = {p["parameter"]: float(p["error"]) for p in cmp["parameters"] if p["error"] is not None}
    verdict = _loop.judge(result, errors)
    worst_s, worst_s_v = verdict.worst("sigma")
    worst_e, worst_e_v = verdict.worst("error")
    return {
        "status": result["status"],
        "exit_code": entry["exit_code"],
        "solve_wall_s": wall,
        "sigma": {k: v for k, v in _loop.estimated_sigmas(result).items()},
        "error": {k: errors.get(k) for k in verdict.sigma_over_tol},
        "sigma_over_tol": verdict.sigma_over_tol,
        "error_over_tol": verdict.error_over_tol,
        "n_params": len(verdict.sigma_over_tol),
        "n_sigma_met": sum(v <= 1.0 for v in verdict.sigma_over_tol.values()),
        "n_error_met": sum(v <= 1.0 for v in verdict.error_over_tol.values()),
        "worst_sigma": [worst_s, worst_s_v],
        "worst_error": [worst_e, worst_e_v],
        "converged": verdict.converged,
    }


# ------------------------------------------------------------------------------------ the methods
NextFn = Callable[[Cell, Any, Path, int], tuple[dict[str, Any] | Path | None, dict[str, Any]]]


def recipe_next(method: str, world_obj: Any, s: Settings) -> NextFn:
    """The next chunk of a fixed recipe, shrunk or mirrored to fit where the robot stands."""
    name, mirror_ok = RECIPES[method]
    doc = yaml.safe_load((MOTIONS / f"{name}.yaml").read_text(encoding="utf-8"))

    def nxt(cell: Cell, start: Any, run: Path, k: int) -> tuple[dict[str, Any] | None, dict[str, Any]]:
        fitted = _loop.fit_recipe(world_obj, name, doc["primitives"], s.limits, start, s.radius_m, mirror_ok)
        if fitted is None:
            return None, {"stop": "no_fit"}
        return fitted.motion, {"scale": fitted.scale, "mirrored": fitted.mirrored}

    return nxt


def random_next(world_obj: Any, s: Settings, seed: int, world: str) -> NextFn:
    rng = np.random.default_rng([seed, WORLDS.index(world) if world in WORLDS else 99, 7])

    def nxt(cell: Cell, start: Any, run: Path, k: int) -> tuple[dict[str, Any] | None, dict[str, Any]]:
        motion, rejected = _loop.random_chunk(rng, world_obj, start, s.limits, s.radius_m, s.chunk_s)
        if motion is None:
            return None, {"stop": "no_fit", "rejected": rejected}
        return motion, {"rejected": rejected, "primitives": motion["primitives"]}

    return nxt


def plan_next_next(s: Settings, cost: str) -> NextFn:
    def nxt(cell: Cell, start: Any, run: Path, k: int) -> tuple[Path | None, dict[str, Any]]:
        plan_path = cell_dir(s, cell) / f"plan_{k}.yaml"
        t0 = time.perf_counter()
        extra = ["--config", str(s.plan_config)] if s.plan_config is not None else []
        proc = calibtool("plan-next", str(run), "--out", str(plan_path), "--cost", cost, *extra)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 9) or not plan_path.exists():  # 9: no_gain, a plan file all the same
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            return None, {"stop": "plan_error", "error": tail, "plan_wall_s": wall}
        plan = yaml.safe_load(plan_path.read_text(encoding="utf-8"))
        info: dict[str, Any] = {
            "plan_status": plan.get("status"),
            "predicted": _loop.flat_predicted(plan),
            "plan_wall_s": wall,
        }
        if plan.get("status") in ("converged", "no_gain"):
            info["stop"] = f"plan_{plan['status']}"
            return None, info
        return plan_path, info

    return nxt


# --------------------------------------------------------------------------------------- the loop
def seed_dir(s: Settings, world: str, seed: int, full: bool) -> Path:
    return s.work / world / f"s{seed}{'_full' if full else ''}"


def cell_dir(s: Settings, cell: Cell) -> Path:
    """Where a cell's logs and plans go (its solves go to the rounds' batch directories)."""
    return seed_dir(s, cell.world, cell.seed, cell.full) / cell.method


def job_name(world: str, seed: int, full: bool, what: str) -> str:
    """Batch job (run directory) name: ``<world>_s<seed>[_full]_<method>_<k>`` or ``..._first``."""
    return f"{world}_s{seed}{'_full' if full else ''}_{what}"


def run_dir(s: Settings, k: int, name: str) -> Path:
    from calibtool.batch.run import RUNS

    return s.work / "batch" / f"round_{k:02d}" / RUNS / name


FirstKey = tuple[str, int, bool]  # (world, seed, full resolution)


def first_drives(keys: list[FirstKey], s: Settings, jobs: int) -> dict[FirstKey, dict[str, Any]]:
    """The first drive of every (world, seed, full) and its solve, shared by every method of it:
    the simulations (``jobs`` at once), then round 0, one batch of their solves."""
    from calibtool.sim.loading import load_world

    def simulate_first(key: FirstKey) -> dict[str, Any]:
        world, seed, full = key
        print(f"first drive of {world}, seed {seed}{' (full resolution)' if full else ''} ...", flush=True)
        base = seed_dir(s, *key) / "first"
        base.mkdir(parents=True, exist_ok=True)
        start = load_world(world).start_pose
        return simulate_cached(
            world, MOTIONS / f"{FIRST_DRIVE}.yaml", base / "log_0", log_seed(seed, 0), start, full
        )

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        sims = list(pool.map(simulate_first, keys))
    names = [job_name(*key, "first") for key in keys]
    entries = solve_round(
        0, [_loop.SolveJob(n, (sim["log"],)) for n, sim in zip(names, sims, strict=True)], s
    )
    return {
        key: {"sim": sim, "judged": judge_entry(entries[n], sim["truth"]), "run": run_dir(s, 0, n)}
        for key, sim, n in zip(keys, sims, names, strict=True)
    }


@dataclass
class Track:
    """A cell on its way through the rounds: what its next round starts from."""

    cell: Cell
    nxt: NextFn
    logs: list[str]
    truth: str
    start: Any
    judged: dict[str, Any]
    run: Path
    t_drive: float
    dist: float
    pending: tuple[str, dict[str, Any], dict[str, Any]] | None = None
    """The drive simulated for the round being solved: (motion name, its info, the simulation)."""
    nxt_strict: NextFn | None = None
    """plan-next with the strict stop ratio (planners only)."""


def start_track(cell: Cell, s: Settings, first: dict[str, Any]) -> Track:
    """A cell after its (shared) first drive: the method's chooser and the first step."""
    from calibtool.sim.loading import load_world
    from calibtool.sim.world import World

    t0 = time.perf_counter()
    world_obj = World(load_world(cell.world))
    if cell.method in RECIPES:
        nxt = recipe_next(cell.method, world_obj, s)
    elif cell.method == "random":
        nxt = random_next(world_obj, s, cell.seed, cell.world)
    else:
        nxt = plan_next_next(s, PLANNERS[cell.method])
    strict = None
    if cell.method in PLANNERS and s.strict_plan_config is not None:
        strict = plan_next_next(replace(s, plan_config=s.strict_plan_config), PLANNERS[cell.method])
    cell_dir(s, cell).mkdir(parents=True, exist_ok=True)
    sim, judged = first["sim"], first["judged"]
    t_drive, dist = sim["duration_s"], sim["distance_m"]
    cell.steps.append(_step(0, FIRST_DRIVE, {}, sim, judged, t_drive, dist))
    cell.wall_s += time.perf_counter() - t0
    return Track(
        cell,
        nxt,
        [sim["log"]],
        sim["truth"],
        sim["end"],
        judged,
        first["run"],
        t_drive,
        dist,
        nxt_strict=strict,
    )


def prepare(tr: Track, k: int, s: Settings) -> _loop.SolveJob | None:
    """Round k of a cell up to its solve: stop, or choose and simulate the next drive."""
    t0 = time.perf_counter()
    try:
        return _prepare(tr, k, s)
    finally:
        cell = tr.cell
        cell.wall_s += time.perf_counter() - t0
        if cell.stop:
            print(
                f"  {cell.tag}: {cell.stop} after {len(cell.steps)} logs, {tr.t_drive:.0f} s, "
                f"{tr.dist:.1f} m ({cell.wall_s:.0f} s wall)",
                flush=True,
            )


def _prepare(tr: Track, k: int, s: Settings) -> _loop.SolveJob | None:
    cell, judged = tr.cell, tr.judged
    if judged["status"] == "error":
        cell.stop = "solve_error"
        return None
    if judged["converged"] and cell.method not in PLANNERS:
        cell.stop = "converged"
        return None
    stall = stalled(cell.steps) if cell.method in RECIPES else None
    if stall is not None:
        cell.stop = "stalled"
        cell.steps[-1]["stalled"] = stall
        return None
    motion, info = tr.nxt(cell, tr.start, tr.run, k)
    if info.get("stop") == "plan_converged" and not judged["converged"] and tr.nxt_strict is not None:
        # the plan's stop rule fired while a true error was still beyond its tolerance: the metric
        # is the same for every method (every sigma AND every true error within tolerance), so the
        # cell goes on, with plan-next asked for every sigma within half its tolerance
        motion, info = tr.nxt_strict(cell, tr.start, tr.run, k)
        info["premature_stop"] = True
    if cell.method in PLANNERS:
        cell.steps[-1]["plan"] = info
    if motion is None:
        cell.stop = info.get("stop", "no_motion")
        if cell.stop == "plan_converged" and judged["converged"]:
            cell.stop = "converged"
        return None
    if judged["converged"]:  # plan-next says there is more to gain, but the truth says done
        cell.stop = "converged"
        return None
    length = _loop.chunk_duration_s(motion)
    if tr.t_drive + length > s.budget_s:
        cell.stop = "budget"
        return None
    try:
        sim = simulate_cached(
            cell.world, motion, cell_dir(s, cell) / f"log_{k}", log_seed(cell.seed, k), tr.start, cell.full
        )
    except Exception as err:  # a colliding plan is a result of the cell, not a crash of the bench
        cell.stop = "simulate_error"
        cell.steps[-1]["simulate_error"] = str(err).splitlines()[0]
        return None
    tr.logs.append(sim["log"])
    name = motion.name if isinstance(motion, Path) else motion["name"]
    tr.pending = (name, info, sim)
    return _loop.SolveJob(job_name(cell.world, cell.seed, cell.full, f"{cell.method}_{k}"), tuple(tr.logs))


def stalled(steps: list[dict[str, Any]]) -> str | None:
    """The parameter that stalls a recipe cell (see STALL_RATIO), or None."""
    if len(steps) < 3:
        return None
    ratios = [st.get("sigma_over_tol") or {} for st in steps[-3:]]
    for label, now in ratios[-1].items():
        before = [r.get(label) for r in ratios[:-1]]
        if now <= STALL_RATIO or any(b is None or b <= 0 for b in before):
            continue
        chain = [*before, now]
        if all(b - a < STALL_GAIN * b for b, a in pairwise(chain)):
            return label
    return None


def absorb(tr: Track, k: int, entry: dict[str, Any], s: Settings) -> None:
    """Round k of a cell after its solve: the solve judged, the step recorded."""
    t0 = time.perf_counter()
    if tr.pending is None:
        raise ValueError(f"{tr.cell.tag}: round {k} solved without a drive simulated for it")
    name, info, sim = tr.pending
    tr.pending = None
    tr.judged = judge_entry(entry, tr.truth)
    tr.t_drive += sim["duration_s"]
    tr.dist += sim["distance_m"]
    tr.cell.steps.append(_step(k, name, info, sim, tr.judged, tr.t_drive, tr.dist))
    tr.start = sim["end"]
    tr.run = run_dir(s, k, entry["name"])
    tr.cell.wall_s += time.perf_counter() - t0 + (entry["time_s"] or 0.0)


def _step(
    k: int, name: str, info: dict[str, Any], sim: dict[str, Any], judged: dict[str, Any], t: float, d: float
) -> dict[str, Any]:
    return {
        "step": k,
        "motion": name,
        "info": {key: v for key, v in info.items() if key != "stop"},
        "duration_s": sim["duration_s"],
        "distance_m": sim["distance_m"],
        "start_world": sim["start_world"],
        "cum_time_s": t,
        "cum_distance_m": d,
        "sim_wall_s": sim["sim_wall_s"],
        **judged,
    }


# ------------------------------------------------------------------------------------ the figures
def cell_summary(cell: Cell) -> dict[str, Any]:
    last = cell.steps[-1]
    conv = cell.stop == "converged"
    return {
        "world": cell.world,
        "method": cell.method,
        "seed": cell.seed,
        "full_resolution": cell.full,
        "stop": cell.stop,
        "converged": conv,
        "logs": len(cell.steps),
        "time_s": last["cum_time_s"],
        "distance_m": last["cum_distance_m"],
        "time_to_converge_s": last["cum_time_s"] if conv else None,
        "distance_to_converge_m": last["cum_distance_m"] if conv else None,
        "final_status": last.get("status"),
        "final_error": last.get("error"),
        "final_worst_sigma": last.get("worst_sigma"),
        "final_worst_error": last.get("worst_error"),
        "premature_stops": sum(bool((st.get("plan") or {}).get("premature_stop")) for st in cell.steps),
        "wall_s": cell.wall_s,
    }


def prediction_ratios(cell: Cell) -> list[float]:
    """predicted / realized sigma per parameter, for every plan followed by a solve."""
    out = []
    for prev, nxt in zip(cell.steps, cell.steps[1:], strict=False):
        pred = (prev.get("plan") or {}).get("predicted") or {}
        for label, p in pred.items():
            r = (nxt.get("sigma") or {}).get(label)
            if r:
                out.append(p / r)
    return out


def final_errors_over_sigma(cells: list[Cell]) -> dict[str, list[float]]:
    """Per parameter label, true error / sigma of each cell's last solve with status ok."""
    out: dict[str, list[float]] = {}
    for c in cells:
        last = next((s for s in reversed(c.steps) if s.get("status") == "ok"), None)
        if last is None:
            continue
        for label, e in (last.get("error") or {}).items():
            sg = (last.get("sigma") or {}).get(label)
            if e is not None and sg:
                out.setdefault(label, []).append(float(e) / float(sg))
    return out


def honesty(cells: list[Cell]) -> tuple[dict[str, Any], str]:
    """The last ok solves against their truth: beyond 3 sigma, and the yaws' mean error / sigma
    (a mean far from 0 with many cells is a bias the seeds share, not noise)."""
    z = final_errors_over_sigma(cells)
    every = [v for vs in z.values() for v in vs]
    yaws = {k: v for k, v in z.items() if k.endswith(".yaw")}
    out: dict[str, Any] = {
        "parameters": len(every),
        "beyond_3_sigma": int(sum(abs(v) > 3 for v in every)),
        "yaw_mean_error_over_sigma": {k: float(np.mean(v)) for k, v in sorted(yaws.items())},
        "yaw_rms_error_over_sigma": {
            k: float(np.sqrt(np.mean(np.square(v)))) for k, v in sorted(yaws.items())
        },
    }
    cells_n = max((len(v) for v in yaws.values()), default=0)
    mean, rms = out["yaw_mean_error_over_sigma"], out["yaw_rms_error_over_sigma"]
    per_yaw = ", ".join(f"{k.split('.')[0]} {mean[k]:+.2f} ({rms[k]:.2f})" for k in sorted(yaws))
    text = (
        f"  last ok solves ({cells_n} cells): {out['beyond_3_sigma']} of {out['parameters']} "
        f"parameters beyond 3 sigma; yaw error/sigma mean (RMS): {per_yaw}"
    )
    return out, text


def median_inf(values: list[float | None]) -> float:
    """Median with failures (None) counted as infinitely long."""
    if not values:
        return math.nan
    return float(np.median([math.inf if v is None else v for v in values]))


def _finite_or(v: float, word: str) -> float | str:
    return v if math.isfinite(v) else word


def summarize(cells: list[Cell]) -> tuple[dict[str, Any], list[str]]:
    by_world: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for c in cells:
        if not c.full:
            by_world.setdefault(c.world, {}).setdefault(c.method, []).append(cell_summary(c))
    out: dict[str, Any] = {}
    text: list[str] = []
    for world, methods in by_world.items():
        rows, w_out = [], {}
        for method, cs in methods.items():
            m = {
                "cells": len(cs),
                "success_rate": sum(c["converged"] for c in cs) / len(cs),
                "median_time_s": median_inf([c["time_to_converge_s"] for c in cs]),
                "median_distance_m": median_inf([c["distance_to_converge_m"] for c in cs]),
                "stops": sorted({c["stop"] for c in cs}),
                "premature_stops": sum(c["premature_stops"] for c in cs),
            }
            w_out[method] = m
            rows.append(
                [
                    method,
                    m["cells"],
                    f"{100 * m['success_rate']:.0f} %",
                    _finite_or(m["median_time_s"], "never"),
                    _finite_or(m["median_distance_m"], "never"),
                    ", ".join(m["stops"]),
                    m["premature_stops"] if method in PLANNERS else "-",
                ]
            )
        fixed = {k: v for k, v in w_out.items() if k in RECIPES and v["success_rate"] > 0}
        best = (
            min(fixed, key=lambda k: (-fixed[k]["success_rate"], fixed[k]["median_time_s"]))
            if fixed
            else None
        )
        extra: dict[str, Any] = {"best_fixed_recipe": best}
        if "plan-next" in w_out:
            pn = w_out["plan-next"]["median_time_s"]
            for other in ([best] if best else []) + (
                ["random", "back-and-forth"] if world == "corridor" else []
            ):
                if other in w_out:
                    extra[f"plan_next_over_{other}"] = pn / w_out[other]["median_time_s"]
        world_cells = [c for c in cells if c.world == world and not c.full]
        honest, honest_text = honesty(world_cells)
        out[world] = {"methods": w_out, **extra, "final_solves": honest}
        title = f"{world}: median driving until converged (failures count as infinite)"
        header = ["method", "cells", "success", "median s", "median m", "stops", "early stops"]
        text.append(table(header, rows, title))
        ran = any(k in RECIPES for k in w_out)
        text.append(
            f"  best fixed recipe: {best or ('none converged' if ran else 'none run')}"
            + "".join(
                f"; {k.replace('_', ' ')} {v:.2f}" for k, v in extra.items() if k != "best_fixed_recipe"
            )
        )
        text.append(honest_text)
    ratios = [r for c in cells for r in prediction_ratios(c)]
    if ratios:
        lo, hi = PREDICTION_BAND
        inside = float(np.mean([(lo <= r <= hi) for r in ratios]))
        out["prediction"] = {
            "ratios": len(ratios),
            "fraction_in_band": inside,
            "band": PREDICTION_BAND,
            "median_ratio": float(np.median(ratios)),
        }
        text.append(
            f"plan-next predicted/realized sigma: {100 * inside:.0f} % of {len(ratios)} in "
            f"[{lo}, {hi}], median {np.median(ratios):.2f}"
        )
    return out, text


def print_summary(path: Path) -> int:
    """The summary tables of a result file written earlier (cells as they ended)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        cells = [
            Cell(c["world"], c["method"], int(c["seed"]), bool(c["full_resolution"]), c["steps"], c["stop"])
            for c in data["cells"]
        ]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(f"{path}: not a result file of bench_planning.py ({err})") from None
    print(f"{path}: {len(cells)} cells; settings {json.dumps(data.get('settings', {}))}")
    print("\n" + "\n\n".join(summarize(cells)[1]))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", default=",".join(WORLDS), help=f"comma-separated, of {', '.join(WORLDS)}")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, of {', '.join(METHODS)}")
    ap.add_argument("--seeds", type=int, default=10, help="seeds per (world, method) (default 10)")
    ap.add_argument("--budget-s", type=float, default=300.0, help="driving time budget per cell, s")
    ap.add_argument("--chunk-s", type=float, default=15.0, help="length of a random chunk, s")
    ap.add_argument(
        "--full-resolution",
        action="store_true",
        help="add one cell (first world, plan-next or else the first method, seed 0) at the robot's "
        "full sensor rates",
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="batch workers solving a round's solves at once, and cells simulated / planned at once "
        "between rounds (default: the cores)",
    )
    ap.add_argument(
        "--dask", action="store_true", help="solve the rounds on a Dask LocalCluster of --jobs workers"
    )
    ap.add_argument(
        "--work",
        type=Path,
        default=None,
        help="keep logs, plans and the rounds' batch directories here (default: a temp dir); "
        "rerun with the same DIR to resume: finished simulations and solves are skipped",
    )
    ap.add_argument(
        "--no-cache",
        action="store_true",
        help="measure every log's front end in every solve (default: WORK/cache keeps each log's "
        "measurements for its later solves, as `calibtool batch --cache`; the results are the same)",
    )
    ap.add_argument("--out", type=Path, default=Path("bench/results/planning.json"), help="result file")
    ap.add_argument(
        "--summarize",
        type=Path,
        default=None,
        metavar="RESULT.json",
        help="print the tables of a result file this script wrote (this code's summary), run nothing",
    )
    args = ap.parse_args()
    if args.summarize is not None:
        return print_summary(args.summarize)
    worlds = [w for w in args.worlds.split(",") if w]
    methods = [m for m in args.methods.split(",") if m]
    for label, got, known in (("world", worlds, WORLDS), ("method", methods, METHODS)):
        bad = [g for g in got if g not in known]
        if bad or not got:
            raise SystemExit(
                f"unknown {label} {', '.join(bad) or '(none)'}; expected some of {', '.join(known)}"
            )
    if args.seeds < 1 or args.budget_s <= 0 or args.chunk_s <= 0 or args.jobs < 1:
        raise SystemExit("--seeds and --jobs must be >= 1, --budget-s and --chunk-s > 0")
    if args.out.suffix != ".json" or args.out.parent.resolve() != RESULTS_DIR.resolve():
        raise SystemExit(
            f"--out must be a .json file in {RESULTS_DIR} (got {args.out}); the result files live there"
        )
    from calibtool.planning.settings import PlanningConfig

    # plan with the simulated robot's own footprint, as a user sets it for their robot
    robot = yaml.safe_load((ROOT / "configs/sim/robots/jeeves.yaml").read_text(encoding="utf-8"))
    pcfg = PlanningConfig(footprint_radius_m=float(robot["footprint_radius_m"]))
    t_start = time.perf_counter()
    tmp = None if args.work else tempfile.mkdtemp(prefix="bench_planning_")
    work = args.work or Path(tmp or "")
    work.mkdir(parents=True, exist_ok=True)
    plan_config = work / "planning.yaml"
    plan_config.write_text(yaml.safe_dump({"planning": {"footprint_radius_m": pcfg.footprint_radius_m}}))
    strict_config = work / "planning_strict.yaml"
    strict_config.write_text(
        yaml.safe_dump(
            {
                "planning": {
                    "footprint_radius_m": pcfg.footprint_radius_m,
                    "stop_sigma_ratio": STRICT_STOP_RATIO,
                }
            }
        )
    )
    s = Settings(
        args.budget_s,
        args.chunk_s,
        pcfg.footprint_radius_m + pcfg.clearance_m,
        _loop.limits_doc(pcfg),
        work,
        plan_config=plan_config,
        strict_plan_config=strict_config,
        cache=None if args.no_cache else work / "cache",
    )
    cells = [Cell(w, m, seed) for w in worlds for seed in range(args.seeds) for m in methods]
    if args.full_resolution:
        full_method = "plan-next" if "plan-next" in methods else methods[0]
        cells.append(Cell(worlds[0], full_method, 0, full=True))
    first_len = _loop.chunk_duration_s(MOTIONS / f"{FIRST_DRIVE}.yaml")
    print(
        f"settings: worlds {worlds}, methods {methods}, seeds {args.seeds}, budget {args.budget_s:.0f} s "
        f"of driving per cell, random chunks {args.chunk_s:.0f} s, first drive {FIRST_DRIVE} "
        f"({first_len:.1f} s), footprint {pcfg.footprint_radius_m} m + clearance {pcfg.clearance_m} m, "
        f"limits {s.limits}, reduced sensors {REDUCED}"
        f"{', one full-resolution cell' if args.full_resolution else ''}, "
        f"jobs {args.jobs}, work {work}, front-end cache {s.cache or 'none'}"
    )
    print(
        f"{len(cells)} cells; a cell that never converges solves up to ~{args.budget_s / args.chunk_s:.0f} "
        "times, each on every log so far; the cells run in lock-step rounds, round k one batch of "
        "every active cell's k-th solve",
        flush=True,
    )
    out: dict[str, Any] = {
        "machine": machine(),
        "settings": {
            **vars(args),
            "work": str(work),
            "out": str(args.out),
            "radius_m": s.radius_m,
            "limits": s.limits,
        },
    }
    from calibtool.batch.backends import DaskBackend, ProcessPool
    from calibtool.errors import CalibtoolError

    try:
        with DaskBackend(args.jobs) if args.dask else ProcessPool(args.jobs) as backend:
            s.backend = backend
            keys = sorted({(c.world, c.seed, c.full) for c in cells})
            firsts = first_drives(keys, s, args.jobs)
            tracks = [start_track(c, s, firsts[(c.world, c.seed, c.full)]) for c in cells]
            rounds = _loop.lockstep(
                tracks,
                lambda tr, k: prepare(tr, k, s),
                lambda k, solves: solve_round(k, solves, s),
                lambda tr, k, entry: absorb(tr, k, entry, s),
                args.jobs,
            )
        print(f"{rounds + 1} rounds, {(time.perf_counter() - t_start) / 60:.1f} min", flush=True)
    except CalibtoolError as err:  # no Dask, an unwritable --work: one line
        raise SystemExit(str(err)) from err
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    done = cells
    rows = []
    for c in done:
        cs = cell_summary(c)
        ws, we = cs["final_worst_sigma"] or [None, None], cs["final_worst_error"] or [None, None]
        rows.append(
            [
                c.tag,
                cs["stop"],
                cs["logs"],
                cs["time_s"],
                cs["distance_m"],
                cs["final_status"],
                f"{ws[0]} {ws[1]:.2f}" if ws[0] else "-",
                f"{we[0]} {we[1]:.2f}" if we[0] else "-",
                f"{c.wall_s:.0f}",
            ]
        )
    print(
        table(
            [
                "cell",
                "stop",
                "logs",
                "drive s",
                "dist m",
                "status",
                "worst sigma/tol",
                "worst error/tol",
                "wall s",
            ],
            rows,
            "\nper cell (the last solve)",
        )
    )
    summary, text = summarize(done)
    print("\n" + "\n\n".join(text))
    out["cells"] = [{**cell_summary(c), "steps": [_plain_step(st) for st in c.steps]} for c in done]
    out["summary"] = summary
    return finish(args.out.name.removesuffix(".json"), out, t_start)


def _plain_step(st: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in st.items() if k not in ("end",)}


if __name__ == "__main__":
    raise SystemExit(main())
