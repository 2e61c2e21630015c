"""Speed of `calibtool plan-next`: whole processes on a solved run, candidates evaluated per second.

Solves the straight sample log once (its lever arms and angular scale left open, so every
primitive has something to gain), then runs `python -m calibtool plan-next RUN --out PLAN.yaml`
in alternating rounds at each horizon, with one process (`--jobs 1`) and with the default (the
cores), both with `--no-plot`, and with the default and plan.png drawn (as a user runs it).
Prints per configuration the median wall time of the whole process, the candidates evaluated and
plan-next's own time (`time_s` of `plan-next --json`: from reading the run directory to the plan,
without the imports and plan.png).

Usage (from the project root):
    .venv/bin/python bench/bench_plan_next.py                 # horizons 1 and 2, 3 rounds
    .venv/bin/python bench/bench_plan_next.py --rounds 5 --horizons 1,2,3
    .venv/bin/python bench/bench_plan_next.py --root ../main  # time another checkout's code (before/after)
    .venv/bin/python bench/bench_plan_next.py --beam-width 2  # planning.beam_width (default: the config's)
Target (issue "plan-next"): under 2 s median for at least 50 candidates on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, SAMPLE_LOGS, finish, machine, table


def _run(args: list[str], root: Path) -> tuple[float, dict[str, Any]]:
    env = dict(os.environ, PYTHONPATH=str(root))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "calibtool", *args], env=env, capture_output=True, text=True, check=False
    )
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 6, 9):  # 6: the straight sample is degenerate on purpose; 9: no_gain
        raise SystemExit(f"calibtool {' '.join(args)} exited {proc.returncode}: {proc.stderr.strip()[-300:]}")
    return wall, json.loads(proc.stdout) if proc.stdout.strip().startswith("{") else {}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--horizons", default="1,2")
    ap.add_argument("--log", type=Path, default=SAMPLE_LOGS / "jeeves_room_straight")
    ap.add_argument("--root", type=Path, default=ROOT, help="calibtool checkout whose code is timed")
    ap.add_argument("--beam-width", type=int, default=None, help="planning.beam_width for every run")
    args = ap.parse_args()
    root = args.root.resolve()
    t_start = time.perf_counter()
    horizons = [int(h) for h in args.horizons.split(",")]
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_plan_next_") as tmp:
        run = Path(tmp) / "run"
        wall_solve, _ = _run(["solve", str(args.log), "--out", str(run), "--no-html", "-q"], root)
        extra: list[str] = []
        if args.beam_width is not None:
            planning_yaml = Path(tmp) / "planning.yaml"
            planning_yaml.write_text(f"planning:\n  beam_width: {args.beam_width}\n", encoding="utf-8")
            extra = ["--config", str(planning_yaml)]
        cores = os.cpu_count() or 1
        configs = [(h, j, plot) for h in horizons for j, plot in ((1, False), (cores, False), (cores, True))]
        walls: dict[tuple[int, int, bool], list[float]] = {c: [] for c in configs}
        search: dict[tuple[int, int, bool], list[float]] = {c: [] for c in configs}
        cands: dict[tuple[int, int, bool], int] = {}
        for _ in range(args.rounds):
            for h, j, plot in configs:  # alternating: every configuration once per round
                out = Path(tmp) / f"plan_{h}_{j}_{int(plot)}" / "PLAN.yaml"
                out.parent.mkdir(exist_ok=True)
                argv = ["plan-next", str(run), "--out", str(out), "--horizon", str(h), "-j", str(j), "--json"]
                wall, info = _run([*argv, *extra] if plot else [*argv, *extra, "--no-plot"], root)
                walls[(h, j, plot)].append(wall)
                search[(h, j, plot)].append(float(info["time_s"]))
                cands[(h, j, plot)] = int(info["candidates"])
    load1 = os.getloadavg()
    rows = []
    figures = []
    for h, j, plot in configs:
        w, s = float(np.median(walls[(h, j, plot)])), float(np.median(search[(h, j, plot)]))
        n = cands[(h, j, plot)]
        rows.append(
            [
                h,
                j,
                "yes" if plot else "no",
                n,
                f"{w:.2f}",
                f"{s:.2f}",
                f"{1000 * s / max(n, 1):.0f}",
                "yes" if n >= 50 and w < 2 else "no",
            ]
        )
        figures.append(
            {"horizon": h, "jobs": j, "plan_png": plot, "candidates": n, "wall_s": w, "planning_s": s}
        )
    print(
        table(
            [
                "horizon",
                "jobs",
                "plan.png",
                "candidates",
                "wall s (median)",
                "plan-next's own s",
                "ms / candidate",
                ">= 50 in < 2 s",
            ],
            rows,
            f"plan-next ({root.name}) on {args.log.name} (solved in {wall_solve:.0f} s), "
            f"{args.rounds} alternating rounds, beam width {args.beam_width or 'of the config'}, "
            f"load {load0[0]:.1f} -> {load1[0]:.1f}",
        )
    )
    name = "plan_next" if root == ROOT.resolve() else f"plan_next_{root.name}"
    info = {"root": str(root), "beam_width": args.beam_width, "machine": machine()}
    return finish(name, {**info, "figures": figures, "load": [load0, load1]}, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
