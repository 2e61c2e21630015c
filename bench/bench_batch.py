"""Speed of ``calibtool batch``: solves per worker count and backend, scheduling overhead, drift report.

(a) 8 short simulated logs (6 s of the quick figure-eight, tiny sensors, seeds 0-7, 4 robots)
    solved with ``run_batch`` (no EM, no HTML: the solve's own speed is bench_solve.py's business)
    on 1 and 2 workers of the process pool and of a Dask LocalCluster; the speed-up is the ratio of
    wall times. Every job runs KISS-ICP on ``--kiss-threads`` threads (default 1, the same for 1
    and 2 workers, so that the ratio is the batch's; ``0`` leaves the batch's own choice, the
    cores per worker, under which one worker already uses both cores). Each backend's workers
    are started and have imported the solve before the clock starts (the pool's forkserver
    preload, the cluster's preload), so the ratio is that of the solving, as in a long batch.
(b) scheduling overhead: 1000 trivial tasks (``abs``) through each backend on 2 workers, wall
    time per task.
(c) the drift report (``fleet_report`` and fleet.json's text) over 10 000 synthetic recordings:
    100 robots x 100 recordings x 25 parameters, seeded.
(d) what the machine allows: a fixed pure-Python loop run twice in one process against once in
    each of two processes at the same time; the ratio is the ceiling of any 2-worker speed-up
    at this moment (other users' load takes its share of the cores).

Usage: ``.venv/bin/python bench/bench_batch.py`` (``--skip-solves`` for (b) and (c) only,
``--kiss-threads N``).
Figures also go to bench/results/bench_batch.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import QUICK_FIG8 as MOTION
from _common import TINY_SENSORS as TINY
from _common import finish, machine

from calibtool.batch.backends import DaskBackend, ProcessPool
from calibtool.batch.drift import Recording, Sample, fleet_report
from calibtool.batch.manifest import read_manifest
from calibtool.batch.run import run_batch
from calibtool.result import dumps_json

N_LOGS = 8
DURATION_S = 6.0
TRIVIAL = 1000


def make_logs(work: Path, kiss_threads: int) -> Path:
    """8 simulated logs and their manifest; returns the manifest."""
    from calibtool.pipeline.simulate import simulate

    config = work / "config.yaml"
    threads = {"max_num_threads": kiss_threads}
    config.write_text(json.dumps({"frontend": {"kiss": {"lidar": threads, "rgbd": threads}}}))
    rows = []
    for k in range(N_LOGS):
        log = work / f"log{k}"
        simulate(
            "room", "jeeves", MOTION, log, seed=k, duration_s=DURATION_S, robot_overrides={"sensors": TINY}
        )
        rows.append(f"r{k % 4},2024-0{1 + k // 4}-01,{log.name},{config.name if kiss_threads else ''}")
    manifest = work / "fleet.csv"
    manifest.write_text("robot,recorded,log,config\n" + "\n".join(rows) + "\n")
    return manifest


def solves(manifest: Path, work: Path) -> dict[str, float]:
    """(a): wall time of the 8 solves per backend and worker count."""
    jobs = read_manifest(manifest)
    times: dict[str, float] = {}
    for kind in ("pool", "dask"):
        for n in (1, 2):
            backend: Any = ProcessPool(n) if kind == "pool" else DaskBackend(n)
            with backend:
                if kind == "pool":  # start the forkserver and its workers (preloaded) first
                    list(backend.map_unordered(abs, list(range(n))))
                t0 = time.perf_counter()
                summary = run_batch(jobs, work / f"{kind}{n}", backend, em=False, html=False)
                times[f"{kind}{n}"] = time.perf_counter() - t0
            bad = [e["name"] for e in summary.entries if e["status"] not in ("ok", "degenerate")]
            if bad:
                raise SystemExit(f"bench_batch: jobs without a result on {kind}{n}: {bad}")
            print(f"  {kind} x{n}: {times[f'{kind}{n}']:.1f} s", file=sys.stderr, flush=True)
    return times


def overhead() -> dict[str, float]:
    """(b): seconds per trivial task on 2 workers."""
    out = {}
    for kind in ("pool", "dask"):
        backend: Any = ProcessPool(2) if kind == "pool" else DaskBackend(2)
        with backend:
            list(backend.map_unordered(abs, [0, 1]))  # workers up
            t0 = time.perf_counter()
            results = dict(backend.map_unordered(abs, list(range(-TRIVIAL, 0))))
            out[kind] = (time.perf_counter() - t0) / TRIVIAL
        assert results == {i: TRIVIAL - i for i in range(TRIVIAL)}
    return out


def synthetic_recordings(rng: np.random.Generator) -> list[Recording]:
    """100 robots x 100 recordings x 25 parameters, values drifting by seeded random walks."""
    labels = [f"s{k // 6}.{p}" for k, p in enumerate(["x", "y", "z", "roll", "pitch", "yaw"] * 4)] + [
        "odometry.s"
    ]
    recs = []
    start = datetime(2024, 1, 1)
    for r in range(100):
        walk = np.cumsum(rng.normal(0.0, 0.002, size=(100, len(labels))), axis=0)
        status = rng.choice(["ok", "ok", "ok", "degenerate", "error"], size=100)
        for k in range(100):
            params = (
                {}
                if status[k] == "error"
                else {
                    lab: Sample(float(walk[k, j]), 0.001, "observable", 0.005, "m")
                    for j, lab in enumerate(labels)
                }
            )
            recs.append(
                Recording(f"r{r}_{k}", f"r{r}", start + timedelta(days=k), str(status[k]), params=params)
            )
    return recs


def drift() -> dict[str, float]:
    """(c): seconds for the drift report and fleet.json's text over 10 000 recordings."""
    recs = synthetic_recordings(np.random.default_rng(0))
    t0 = time.perf_counter()
    report = fleet_report(recs)
    t1 = time.perf_counter()
    text = dumps_json(report)
    t2 = time.perf_counter()
    return {"report_s": t1 - t0, "json_s": t2 - t1, "flagged": len(report["flagged"]), "mb": len(text) / 1e6}


def busy(n: int) -> int:
    """A fixed amount of CPU work."""
    total = 0
    for i in range(n):
        total += i * i % 7
    return total


def machine_ratio(n: int = 20_000_000) -> dict[str, float]:
    """(d): wall time of two loops in one process against one loop in each of two processes."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        pool.map(busy, [1, 1])  # workers up
        t0 = time.perf_counter()
        pool.apply(busy, (n,))
        pool.apply(busy, (n,))
        t1 = time.perf_counter()
        pool.map(busy, [n, n], chunksize=1)
        t2 = time.perf_counter()
    return {"serial_s": t1 - t0, "parallel_s": t2 - t1, "ratio": (t1 - t0) / (t2 - t1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-solves", action="store_true", help="only (b) and (c)")
    ap.add_argument("--kiss-threads", type=int, default=1, help="KISS-ICP threads per job (0: the batch's)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    out: dict[str, Any] = {"machine": machine()}
    print(f"load before: {out['machine']['loadavg_1_5_15']}", file=sys.stderr)
    lines = [f"{'measure':52s} {'value':>12s}  target"]
    if not args.skip_solves:
        with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
            work = Path(tmp)
            manifest = make_logs(work, args.kiss_threads)
            t = solves(manifest, work)
        out["solves_s"] = t
        out["kiss_threads"] = args.kiss_threads
        lines.append(f"{'KISS-ICP threads per job (0: cores per worker)':52s} {args.kiss_threads:12d}")
        for kind, name in (("pool", "process pool"), ("dask", "Dask LocalCluster")):
            lines.append(f"{f'{N_LOGS} solves, {name}, 1 worker (s)':52s} {t[kind + '1']:12.1f}")
            lines.append(f"{f'{N_LOGS} solves, {name}, 2 workers (s)':52s} {t[kind + '2']:12.1f}")
            lines.append(
                f"{f'speed-up 2 vs 1 worker, {name}':52s} {t[kind + '1'] / t[kind + '2']:12.2f}  >= 1.7"
            )
    per_task = overhead()
    out["overhead_s_per_task"] = per_task
    for kind, name in (("pool", "process pool"), ("dask", "Dask LocalCluster")):
        lines.append(
            f"{f'scheduling, {TRIVIAL} trivial tasks, {name} (ms/task)':52s} {per_task[kind] * 1e3:12.3f}"
        )
        lines.append(
            f"{f'  the {TRIVIAL} tasks together (s)':52s} {per_task[kind] * TRIVIAL:12.2f}  < 0.5 per task"
        )
    d = drift()
    out["drift"] = d
    lines.append(f"{'drift report, 10 000 recordings x 25 parameters (s)':52s} {d['report_s']:12.2f}  < 2")
    lines.append(f"{'  fleet.json text of it (s)':52s} {d['json_s']:12.2f}")
    lines.append(f"{'  fleet.json size (MB), robots flagged':52s} {d['mb']:8.1f} {d['flagged']:3d}")
    m = machine_ratio()
    out["machine_ratio"] = m
    label = "machine: 2 loops serial / in 2 processes at once (s)"
    lines.append(f"{label:52s} {m['serial_s']:6.1f} {m['parallel_s']:5.1f}")
    lines.append(f"{'  ceiling of a 2-worker speed-up now':52s} {m['ratio']:12.2f}")
    print("\n".join(lines))
    return finish("bench_batch", out, t_start)


if __name__ == "__main__":
    sys.exit(main())
