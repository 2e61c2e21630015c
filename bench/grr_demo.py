"""Gauge R&R demo: simulate a small repeatability study of calibtool against hand measurement, and report it.

Parts are three sensor mountings of the simulated Jeeves robot (``MOUNTINGS``: the RE05, Kinect and
Xtion re-installed a few cm and degrees apart). Operators are calibration methods:

* ``figure8``: ``calibtool solve`` on a ~24 s figure-eight drive in the room (bench/grr_demo/fig8.yaml);
* ``square``: ``calibtool solve`` on the built-in 1.2 m square (~25 s);
* ``manual``: the hand measurement, i.e. the log's nominal ``/tf_static`` (truth plus a random error
  of 4 cm and 3 degrees drawn from the seed), with the nominal odometry (``NOMINAL_ODOMETRY``) since
  a tape measure cannot see the wheel bias. Written to manual/ in the ``calibration.yaml`` layout.

Trial k of a part has its own seed (sensor noise and hand-measurement error); the calibtool methods
of that trial start from its hand measurement (the log's /tf_static), as on a real robot. The logs
are simulated on ``--jobs`` worker processes; the solves then run as one ``calibtool batch``
(``calibtool.batch``, the fleet code path: a job per trial, robot = part, group = method) on a
process pool of ``--jobs`` workers, one KISS-ICP thread each, so results do not depend on ``--jobs``.

Usage: ``.venv/bin/python bench/grr_demo.py --jobs 2 --out runs/grr_demo`` (``make grr-demo``);
``--no-em`` solves without EM plane re-association (on by default, as in ``calibtool solve``),
``--methods`` picks the operators, ``--quick`` is the
small study of tests/test_grr_demo.py (2 parts, figure8 and manual, 2 trials, ~15 s logs, tiny sensors).
Writes under ``--out``: logs/ (simulated logs and their truth), runs/ (one calibtool run directory
per trial), the batch's batch.json, fleet.csv and fleet.json, solve_config.yaml (the solves'
config), manual/, study.yaml and report/ (``calibtool grr report``), and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from datetime import datetime
from functools import lru_cache
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calibtool.batch.backends import ProcessPool
from calibtool.batch.manifest import Job as BatchJob
from calibtool.batch.run import BATCH_FILE, run_batch
from calibtool.config import CalibConfig, config_from_dict, dump_config, load_config
from calibtool.errors import CalibtoolError
from calibtool.grr.result import GrrStudyResult, SummaryRow, analyze_study
from calibtool.grr.study import StudyInput, assemble, parse_study_yaml
from calibtool.pipeline.grr import grr_report
from calibtool.pipeline.simulate import simulate
from calibtool.result import ResultStatus
from calibtool.sim.loading import load_robot

ROOT = Path(__file__).resolve().parents[1]
FILES = Path(__file__).resolve().parent / "grr_demo"
CONFIG = ROOT / "configs" / "jeeves.yaml"
ROBOT = "jeeves"
WORLD = "room"
SOLVE_CONFIG = "solve_config.yaml"
BATCH_OUTPUTS = ("batch.json", "fleet.csv", "fleet.json", SOLVE_CONFIG)  # the solves ran as a batch
LAYOUT = {"logs", "runs", "manual", "study.yaml", "report", *BATCH_OUTPUTS}
CALIBTOOL_METHODS = ("figure8", "square")
METHODS = ("figure8", "manual", "square")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: tolerance widths (USL - LSL) of the study, in file units (m, rad, odometry scale)
TOLERANCE = {
    "default_translation_m": 0.010,
    "default_rotation_rad": math.radians(0.2),
    "odometry.linear_scale": 0.005,
    "odometry.angular_scale": 0.005,
}

#: the odometry a hand calibration assumes: the nominal wheel geometry (twist_scale parameters)
NOMINAL_ODOMETRY = {"linear_scale": 1.0, "angular_scale": 1.0, "curvature_radpm": 0.0}

#: per sensor: the mounting's offset from the robot file, ((dx, dy, dz) m, (droll, dpitch, dyaw) deg)
MOUNTINGS: dict[str, dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]] = {
    "mount_a": {},  # as in configs/sim/robots/jeeves.yaml
    "mount_b": {  # mast clamp 3 cm lower; Kinect bracket 4 cm forward, tilted 3 deg further down
        "re05": ((0.02, -0.01, -0.03), (0.5, -0.8, 1.5)),
        "kinect": ((0.04, 0.015, -0.02), (-1.0, 3.0, 1.5)),
        "xtion": ((-0.02, 0.015, 0.02), (1.2, -2.0, -2.5)),
    },
    "mount_c": {  # mast clamp 4 cm higher; Kinect 3 cm up, tilted 3 deg up; Xtion turned 3 deg
        "re05": ((-0.015, 0.02, 0.04), (-0.7, 0.6, -2.0)),
        "kinect": ((-0.02, -0.025, 0.03), (1.5, -3.0, -2.0)),
        "xtion": ((0.025, -0.02, -0.015), (-0.8, 2.5, 3.0)),
    },
}

#: reduced sensor rates and resolutions (as in configs/sim/scenarios/jeeves_room_fig8.yaml)
SENSORS_DEMO: dict[str, dict[str, Any]] = {
    "re05": {"rate_hz": 4.0, "azimuth_steps": 200, "quantum_m": 2.0**-9},
    "kinect": {"rate_hz": 5.0, "resolution": [40, 30]},
    "xtion": {"rate_hz": 5.0, "resolution": [32, 24]},
}
SENSORS_QUICK: dict[str, dict[str, Any]] = {
    "re05": {"rate_hz": 4.0, "azimuth_steps": 120, "quantum_m": 2.0**-9},
    "kinect": {"rate_hz": 4.0, "resolution": [24, 18]},
    "xtion": {"rate_hz": 4.0, "resolution": [20, 15]},
}
MOTIONS_DEMO = {"figure8": str(FILES / "fig8.yaml"), "square": "square"}
MOTIONS_QUICK = {"figure8": str(FILES / "fig8_quick.yaml"), "square": "square"}


# -- the plan --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """One calibtool trial: simulate a log of ``part`` driving ``motion``, then solve it."""

    part: str
    method: str
    trial: int
    seed: int
    motion: str
    robot_overrides: dict[str, Any]
    log: Path
    run: Path
    em: bool = False

    @property
    def label(self) -> str:
        """``part/method/trial`` for progress lines."""
        return f"{self.part}/{self.method}/{self.trial}"


@dataclass(frozen=True)
class Plan:
    """Everything the demo does, fixed before any work starts."""

    out: Path
    parts: tuple[str, ...]
    methods: tuple[str, ...]
    trials: int
    seed: int
    sensors: dict[str, dict[str, Any]]
    motions: dict[str, str]
    em: bool = False

    def trial_seed(self, part: str, trial: int) -> int:
        """Seed of one trial of a part: sensor noise and hand-measurement error of all its methods."""
        return self.seed + 100 * self.parts.index(part) + trial

    def calibtool_methods(self) -> tuple[str, ...]:
        """The methods solved by calibtool, in plan order."""
        return tuple(m for m in self.methods if m in CALIBTOOL_METHODS)

    def log_path(self, part: str, method: str, trial: int) -> Path:
        """The simulated log of one calibtool trial."""
        return self.out / "logs" / f"{part}_{method}_{trial}"

    def truth_path(self, part: str, trial: int = 1) -> Path:
        """A truth file of ``part`` (true values and the trial's hand measurement)."""
        return self.out / "logs" / f"{part}_{self.calibtool_methods()[0]}_{trial}.truth.yaml"


def mounting_overrides(part: str, sensors: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``robot_overrides`` of a mounting: moved sensor mounts plus the reduced sensor settings."""
    robot = load_robot(ROBOT)
    out: dict[str, Any] = {name: dict(settings) for name, settings in sensors.items()}
    for name, (dt, drpy_deg) in MOUNTINGS[part].items():
        mount = robot.sensors[name].mount
        t = [round(a + b, 6) for a, b in zip(mount.translation_m, dt, strict=True)]
        rpy = [a + math.radians(b) for a, b in zip(mount.rotation_rpy_rad, drpy_deg, strict=True)]
        out.setdefault(name, {})["mount"] = {"translation_m": t, "rotation_rpy_rad": rpy}
    return {"sensors": out}


def make_jobs(plan: Plan) -> list[Job]:
    """The calibtool trials of ``plan``, in a fixed order."""
    jobs = []
    for part in plan.parts:
        overrides = mounting_overrides(part, plan.sensors)
        for method in plan.calibtool_methods():
            for trial in range(1, plan.trials + 1):
                name = f"{part}_{method}_{trial}"
                jobs.append(
                    Job(
                        part,
                        method,
                        trial,
                        plan.trial_seed(part, trial),
                        plan.motions[method],
                        overrides,
                        plan.log_path(part, method, trial),
                        plan.out / "runs" / name,
                        plan.em,
                    )
                )
    return jobs


# -- the worker ------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def solve_config() -> CalibConfig:
    """configs/jeeves.yaml with one KISS-ICP thread per sensor (results independent of --jobs)."""
    data = load_config(CONFIG).model_dump(mode="json")
    for kind in ("lidar", "rgbd"):
        data["frontend"]["kiss"][kind]["max_num_threads"] = 1
    return config_from_dict(data, f"{CONFIG} (one thread)")


def simulate_job(job: Job) -> float:
    """Simulate one trial's log; returns the wall time s."""
    t0 = time.perf_counter()
    simulate(WORLD, ROBOT, job.motion, job.log, seed=job.seed, robot_overrides=job.robot_overrides)
    return time.perf_counter() - t0


def run_jobs(plan: Plan, jobs: list[Job], n_workers: int, t_start: float) -> str | None:
    """Simulate every trial on ``n_workers`` processes, then solve them all as one ``calibtool
    batch`` (``calibtool.batch``: its process pool, run directories, batch.json and fleet table)
    into ``plan.out``; the first failure, or None."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    say(f"{len(jobs)} logs to simulate on {n_workers} worker(s)", t_start)
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("spawn"))
    try:
        futures = {pool.submit(simulate_job, job): job for job in jobs}
        for done, future in enumerate(as_completed(futures), start=1):
            job = futures[future]
            try:
                wall_s = future.result()
            except CalibtoolError as err:
                return f"{job.label} failed: {err}"
            say(f"{done}/{len(jobs)} simulated {job.label} ({wall_s:.1f} s)", t_start)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    config = plan.out / SOLVE_CONFIG
    config.write_text(dump_config(solve_config()), encoding="utf-8")
    recorded = datetime(2026, 1, 1)
    batch_jobs = [
        BatchJob(j.run.name, j.part, recorded, (j.log,), None, j.method, f"trial {j.label}") for j in jobs
    ]
    say(f"{len(jobs)} calibrations as one batch on {n_workers} worker(s)", t_start)
    with ProcessPool(n_workers) as backend:
        summary = run_batch(
            batch_jobs,
            plan.out,
            backend,
            config=config,
            em=plan.em,
            html=False,
            command=("bench/grr_demo.py",),
            progress=lambda c: say(
                f"{c.done}/{c.total} solved ({c.failed} failed, {c.running} running)", t_start
            ),
        )
    for entry in summary.entries:
        if entry["status"] not in (ResultStatus.OK.value, ResultStatus.DEGENERATE.value):
            why = entry.get("reason") or entry["status"]
            return f"{entry['name']} failed: {why}; see {plan.out / BATCH_FILE}"
    say(f"{len(jobs)} solved in {summary.time_s:.1f} s", t_start)
    return None


def say(message: str, t_start: float) -> None:
    """A progress line on stderr with the elapsed time."""
    print(f"[grr-demo {time.perf_counter() - t_start:6.1f} s] {message}", file=sys.stderr, flush=True)


# -- manual calibrations and the study file ------------------------------------------------------


def nominal_odometry(plan: Plan) -> dict[str, Any]:
    """The uncalibrated odometry in the model calibtool estimated (``NOMINAL_ODOMETRY`` keys it has)."""
    job = make_jobs(plan)[0]
    odometry = json.loads((job.run / "result.json").read_text(encoding="utf-8"))["odometry"]
    params = {k: v for k, v in NOMINAL_ODOMETRY.items() if k in odometry["params"]}
    return {"model": odometry["model"], "params": params}


def write_manual(plan: Plan, part: str, trial: int, odometry: dict[str, Any]) -> Path:
    """The trial's hand measurement as a calibration.yaml-layout file; returns its path."""
    truth = yaml.safe_load(plan.truth_path(part, trial).read_text(encoding="utf-8"))
    doc = {
        "schema_version": 1,
        "base_frame": truth["base_frame"],
        "sensors": truth["nominal"],
        "odometry": odometry,
    }
    path = plan.out / "manual" / f"{part}_{trial}.yaml"
    header = f"# hand measurement of {part}, trial {trial} (seed {plan.trial_seed(part, trial)})\n"
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
    path.write_text(header + text, encoding="utf-8")
    return path


def result_path(plan: Plan, part: str, method: str, trial: int) -> str:
    """Path of a trial's result, relative to the study file."""
    if method == "manual":
        return f"manual/{part}_{trial}.yaml"
    return f"runs/{part}_{method}_{trial}/result.json"


def write_study(plan: Plan) -> Path:
    """study.yaml: tolerances, the truth of every part and every trial; returns its path."""
    trials = [
        {"result": result_path(plan, part, method, k), "part": part, "operator": method, "trial": str(k)}
        for part in plan.parts
        for method in plan.methods
        for k in range(1, plan.trials + 1)
    ]
    study = {
        "schema_version": 1,
        "base_frame": "base_link",
        "tolerance": dict(TOLERANCE),
        "truth": {p: str(plan.truth_path(p).relative_to(plan.out)) for p in plan.parts},
        "trials": trials,
    }
    path = plan.out / "study.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False, default_flow_style=None), encoding="utf-8")
    return path


# -- the summary -----------------------------------------------------------------------------------


def repeatability(study: StudyInput, method: str) -> dict[str, tuple[float, float | None]]:
    """Per parameter: the method's pooled within-part sd (display unit) and 6 sd as % of tolerance."""
    out = {}
    for p in study.parameters:
        cells: dict[str, list[float]] = {}
        for r in p.rows:
            if r.operator == method:
                cells.setdefault(r.part, []).append(r.value)
        sd = float(np.sqrt(np.mean([np.var(v, ddof=1) for v in cells.values()])))
        width = None if p.tolerance is None else p.tolerance.width
        out[p.name] = (sd, None if not width else 600.0 * sd / width)
    return out


def calibtool_only(study_path: Path, plan: Plan) -> GrrStudyResult | None:
    """The Gauge R&R of the calibtool methods alone (no report written); None with fewer than two."""
    methods = plan.calibtool_methods()
    if len(methods) < 2:
        return None
    definition = parse_study_yaml(study_path)
    entries = tuple(e for e in definition.entries if e.operator in methods)
    return analyze_study(assemble(replace(definition, entries=entries), "study_yaml"))


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _num(value: float, unit: str, width: int) -> str:
    """``value`` with the decimals its unit deserves (mm 0.01, deg 0.001, odometry 1e-5)."""
    return f"{value:{width}.{ {'mm': 2, 'deg': 3}.get(unit, 5) }f}"


GRR_HEAD = f"{'%SV GRR':>8s} {'%Tol':>7s} {'ndc':>4s} {'verdict':12s}"


def _grr_cells(row: SummaryRow) -> str:
    ndc = "-" if row.ndc is None else str(row.ndc)
    pct_tol = _pct(row.pct_tolerance_total_grr)
    return f"{row.pct_study_var_total_grr:8.1f} {pct_tol:>7s} {ndc:>4s} {row.verdict:12s}"


def grr_table(result: GrrStudyResult, sub: GrrStudyResult | None) -> list[str]:
    """Lines of the study table: %Study Var, %Tolerance, ndc and verdict (and calibtool's alone)."""
    lines = [f"{'parameter':24s} {'unit':4s} {GRR_HEAD}" + (f" | calibtool only: {GRR_HEAD}" if sub else "")]
    other = {r.parameter: r for r in sub.summary()} if sub else {}
    for r in result.summary():
        line = f"{r.parameter:24s} {r.unit:4s} {_grr_cells(r)}"
        if r.parameter in other:
            line += f" | {'':15s} {_grr_cells(other[r.parameter])}"
        lines.append(line)
    return lines


def method_table(result: GrrStudyResult, study: StudyInput, methods: tuple[str, ...]) -> list[str]:
    """Lines of the per-method table: bias against truth, repeatability sd and its %Tolerance."""
    rep = {m: repeatability(study, m) for m in methods}
    lines = [
        f"{'parameter':24s} {'unit':4s}"
        + "".join(f" | {m + ' bias':>13s} {'sd':>9s} {'%Tol':>6s}" for m in methods)
    ]
    for a in result.parameters:
        bias = {b.operator: b.mean for b in a.bias}
        line = f"{a.name:24s} {a.unit:4s}"
        for m in methods:
            sd, pct = rep[m].get(a.name, (math.nan, None))
            line += f" | {_num(bias.get(m, math.nan), a.unit, 13)} {_num(sd, a.unit, 9)} {_pct(pct):>6s}"
        lines.append(line)
    return lines


def print_summary(plan: Plan, result: GrrStudyResult, study_path: Path, total_s: float) -> None:
    """The summary tables on stdout."""
    study = assemble(parse_study_yaml(study_path), "study_yaml")
    em = "" if plan.em else "; calibtool with --no-em"
    print(
        f"Gauge R&R study: {len(plan.parts)} parts x {len(plan.methods)} methods x {plan.trials} trials"
        f" ({', '.join(plan.methods)}{em}); report: {result.out_dir}"
    )
    print("tolerance widths: " + ", ".join(f"{k} {v:g}" for k, v in TOLERANCE.items()))
    print("\n".join(grr_table(result, calibtool_only(study_path, plan))))
    print("\nper method (bias = mean of measured - true; sd = repeatability; %Tol = 6 sd / tolerance):")
    print("\n".join(method_table(result, study, plan.methods)))
    for name, reason in result.skipped:
        print(f"skipped {name}: {reason}")
    print(f"worst verdict: {result.worst_verdict()}; total run time {total_s:.1f} s")


# -- main ------------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options (see the module doc)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory to create")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the solves (default 2)")
    ap.add_argument("--force", action="store_true", help="replace an existing demo output directory")
    ap.add_argument("--seed", type=int, default=1, help="base seed of the trials (default 1)")
    ap.add_argument("--trials", type=int, default=None, help="trials per part and method (3; quick 2)")
    ap.add_argument(
        "--methods",
        nargs="+",
        choices=METHODS,
        default=None,
        help="calibration methods (default: all three; quick: figure8 manual)",
    )
    ap.add_argument("--quick", action="store_true", help="2 parts, short logs, tiny sensors (for tests)")
    ap.add_argument(
        "--em",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="EM plane re-association (default on, as calibtool solve)",
    )
    ap.add_argument("--no-charts", action="store_true", help="report without PNG charts (faster)")
    args = ap.parse_args(argv)
    args.methods = tuple(dict.fromkeys(args.methods or (("figure8", "manual") if args.quick else METHODS)))
    args.trials = (2 if args.quick else 3) if args.trials is None else args.trials
    if args.jobs < 1 or not 2 <= args.trials <= 99 or args.seed < 0:
        ap.error("--jobs must be >= 1, --trials 2 to 99 (a Gauge R&R repeats each trial), --seed >= 0")
    if len(args.methods) < 2 or not set(args.methods) & set(CALIBTOOL_METHODS):
        ap.error("--methods needs at least two methods, one of them figure8 or square")
    return args


def prepare_out(out: Path, force: bool) -> str | None:
    """Create a fresh ``out`` (replacing a previous demo output with ``force``); an error or None."""
    if out.exists() or out.is_symlink():
        if not force:
            return f"{out} already exists; choose a new --out or pass --force to replace it"
        if not out.is_dir() or out.is_symlink() or not {p.name for p in out.iterdir()} <= LAYOUT:
            return f"{out} holds more than {', '.join(sorted(LAYOUT))}: not a demo output; not replacing it"
        shutil.rmtree(out)
    try:
        for sub in ("logs", "runs", "manual"):
            (out / sub).mkdir(parents=True)
    except OSError as err:
        return f"cannot create {out}: {err.strerror}"
    return None


def run(plan: Plan, jobs: int, charts: bool, t_start: float) -> int:
    """Simulate and solve, write manual results, study and report, print the summary; exit code."""
    failed = run_jobs(plan, make_jobs(plan), jobs, t_start)
    if failed:
        print(f"grr-demo: {failed}", file=sys.stderr)
        return 1
    if "manual" in plan.methods:
        odometry = nominal_odometry(plan)
        for part in plan.parts:
            for trial in range(1, plan.trials + 1):
                write_manual(plan, part, trial, odometry)
    study_path = write_study(plan)
    say("writing the Gauge R&R report", t_start)
    result = grr_report(study_path, plan.out / "report", charts=charts)
    print_summary(plan, result, study_path, time.perf_counter() - t_start)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the demo; 0 on success, 1 when a calibration or the report fails, 2 for bad usage."""
    t_start = time.perf_counter()
    args = parse_args(argv)
    plan = Plan(
        out=args.out.resolve(),
        parts=tuple(MOUNTINGS)[: 2 if args.quick else 3],
        methods=args.methods,
        trials=args.trials,
        seed=args.seed,
        sensors=SENSORS_QUICK if args.quick else SENSORS_DEMO,
        motions=MOTIONS_QUICK if args.quick else MOTIONS_DEMO,
        em=args.em,
    )
    error = prepare_out(plan.out, args.force)
    if error:
        print(f"grr-demo: {error}", file=sys.stderr)
        return 2
    try:
        return run(plan, args.jobs, not args.no_charts, t_start)
    except CalibtoolError as err:
        print(f"grr-demo: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
