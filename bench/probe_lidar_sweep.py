"""Probe: the LiDAR's solved yaw against its sweep rate and azimuth steps, on noise-free logs.

Simulates, per (rate, azimuth steps, seed), the two drives the planning benchmark starts a hall cell
with (1 m straight, then a figure-eight of 0.6 m radius from where it stopped) with every noise
source off: no range or depth noise, no dropout, no encoder noise (the wheels keep the robot's
radius and track biases, which the solve estimates). Then solves both logs twice, zero-config
(clock offsets estimated) and with every clock offset held at its true 0 (a config with
`time_offset: {estimate: false}`), and prints the LiDAR's yaw error against its sigma. An error of
several sigma on such a log is the solver's own (no noise to blame); the planning benchmark's
reduced LiDAR (4 Hz, 200 azimuth steps; its 2 mm point quantum left out) is the first row.
`--hall-cell` drives on as one of that benchmark's hall cells did (a spin, 7.9 m to the south
wall, a figure-eight there, a spin and half a metre: four logs), after which the depth cameras'
yaws are determined too.

Usage (from the project root):
    .venv/bin/python bench/probe_lidar_sweep.py --work /tmp/sweep
    .venv/bin/python bench/probe_lidar_sweep.py --work /tmp/sweep --rates 4 --azimuth-steps 200 --seeds 3
    .venv/bin/python bench/probe_lidar_sweep.py --work /tmp/sweep --rates 4,10 --azimuth-steps 200,900 \
        --seeds 1 --hall-cell
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, finish, machine, table
from _loop import compose, end_pose_in_odom
from bench_real_conditions import REDUCED

WORLD = "hall"
DRIVES: tuple[dict[str, Any], ...] = (
    {
        "name": "straight_1m",
        "limits": {"v_max_mps": 0.5, "w_max_radps": 0.8, "a_max_mps2": 0.5, "alpha_max_radps2": 1.0},
        "primitives": [{"wait": {"duration_s": 0.5}}, {"straight": {"distance_m": 1.0}}],
    },
    {
        "name": "figure_eight_0.6m",
        "limits": {"v_max_mps": 0.5, "w_max_radps": 0.8, "a_max_mps2": 0.5, "alpha_max_radps2": 1.0},
        "primitives": [{"figure_eight": {"radius_m": 0.6, "loops": 1}}],
    },
)
LIMITS = DRIVES[0]["limits"]
#: the four drives of the planning benchmark's hall cell, seed 1 (its first log and plan-next's three
#: plans at `7be4547`): 1 m straight; a figure-eight; a spin, 7.9 m to the south wall and a
#: figure-eight there; a spin and 0.5 m
HALL_CELL: tuple[dict[str, Any], ...] = (
    *DRIVES,
    {
        "name": "transit_and_figure_eight",
        "limits": LIMITS,
        "primitives": [
            {"spin": {"angle_rad": -1.6032090667528938}},
            {"straight": {"distance_m": 7.922188132082881}},
            {"figure_eight": {"radius_m": 0.6}},
        ],
    },
    {
        "name": "spin_and_straight",
        "limits": LIMITS,
        "primitives": [{"spin": {"angle_rad": -1.5707963267948966}}, {"straight": {"distance_m": 0.5}}],
    },
)
FIXED_OFFSETS = """sensors:
  - {name: re05, topic: /re05/points, type: lidar, time_offset: {estimate: false}}
  - {name: kinect, topic: /kinect/depth/points, type: rgbd, time_offset: {estimate: false}}
  - {name: xtion, topic: /xtion/depth/points, type: rgbd, time_offset: {estimate: false}}
"""


def noise_free(rate_hz: float, azimuth_steps: int) -> dict[str, Any]:
    """Robot overrides: every noise source off (not the wheels' biases), the LiDAR at ``rate_hz``
    with ``azimuth_steps``, the depth cameras at the planning benchmark's reduced rates."""
    quiet = {"depth_noise_per_m": 0.0, "dropout": 0.0}
    return {
        "sensors": {
            "re05": {
                "range_noise_m": 0.0,
                "dropout": 0.0,
                "rate_hz": rate_hz,
                "azimuth_steps": azimuth_steps,
            },
            "kinect": {**REDUCED["kinect"], **quiet},
            "xtion": {**REDUCED["xtion"], **quiet},
        },
        "drive": {"encoder": {"ticks_per_rev": 4096, "increment_noise_frac": 0.0}},
    }


def simulate_drives(
    cell: Path, rate_hz: float, azimuth_steps: int, seed: int, drives: tuple[dict[str, Any], ...]
) -> list[Path]:
    from calibtool.pipeline.simulate import simulate
    from calibtool.sim.specs import StartPose

    start = StartPose(xy_m=(0.0, 0.0), yaw_rad=0.0)
    cell.mkdir(parents=True, exist_ok=True)
    logs = []
    for k, motion in enumerate(drives):
        out = cell / f"log_{k}"
        summary = simulate(
            WORLD,
            "jeeves",
            motion,
            out,
            fmt="mcap",
            seed=1 + 1000 * seed + k,
            start_pose=start,
            robot_overrides=noise_free(rate_hz, azimuth_steps),
            truth_rate_hz=50.0,
            check_collisions=True,
            force=True,
        )
        start = compose(start, end_pose_in_odom(summary.trajectory_path))
        logs.append(out)
    return logs


def solve_yaw(logs: list[Path], run: Path, config: Path | None) -> dict[str, Any]:
    """The LiDAR's yaw error and sigma (deg) of one solve of ``logs`` into ``run``."""
    from calibtool.pipeline.compare import compare

    argv = [
        sys.executable,
        "-m",
        "calibtool",
        "solve",
        *map(str, logs),
        "--out",
        str(run),
        "--no-html",
        "-q",
        "--force",
    ]
    if config is not None:
        argv += ["--config", str(config)]
    t0 = time.perf_counter()
    proc = subprocess.run(
        argv, capture_output=True, text=True, check=False, env=dict(os.environ, PYTHONPATH=str(ROOT))
    )
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 6):
        raise SystemExit(f"solve {run} exited {proc.returncode}: {proc.stderr.strip()[-300:]}")
    truth = logs[-1].with_name(logs[-1].name + ".truth.yaml")
    cmp = compare(run / "result.json", truth)
    p = next(q for q in cmp.params if (q.owner, q.name) == ("re05", "yaw"))
    off = next(q for q in cmp.params if (q.owner, q.name) == ("re05", "time_offset_s"))
    # the depth cameras' yaws where the data determine them (after the hall cell's transit)
    cams = {
        q.owner: (math.degrees(q.error), math.degrees(q.sigma or math.nan))
        for q in cmp.params
        if q.name == "yaw" and q.owner != "re05" and q.observable == "observable"
    }
    return {
        "yaw_error_deg": math.degrees(p.error),
        "yaw_sigma_deg": math.degrees(p.sigma or math.nan),
        "offset_error_ms": 1e3 * off.error,
        "camera_yaws_deg": cams,
        "status": "ok" if proc.returncode == 0 else "degenerate",
        "solve_s": wall,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, required=True, help="directory for the logs and runs")
    ap.add_argument("--rates", default="4,10", help="LiDAR sweep rates, Hz (comma-separated)")
    ap.add_argument("--azimuth-steps", default="200,900", help="LiDAR columns per sweep (comma-separated)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument(
        "--hall-cell",
        action="store_true",
        help="the hall cell's four drives (a 7.9 m transit and a figure-eight by the wall added)",
    )
    args = ap.parse_args()
    t_start = time.perf_counter()
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    fixed = work / "fixed_offsets.yaml"
    fixed.write_text(FIXED_OFFSETS, encoding="utf-8")
    drives = HALL_CELL if args.hall_cell else DRIVES
    rows, cells = [], []
    for rate in (float(r) for r in args.rates.split(",")):
        for steps in (int(a) for a in args.azimuth_steps.split(",")):
            for seed in range(args.seeds):
                cell = work / f"r{rate:g}_a{steps}_s{seed}"
                logs = simulate_drives(cell, rate, steps, seed, drives)
                for label, cfg in (("estimated", None), ("held at truth", fixed)):
                    r = solve_yaw(logs, cell / ("run_est" if cfg is None else "run_fixed"), cfg)
                    z = r["yaw_error_deg"] / r["yaw_sigma_deg"]
                    cells.append(
                        {"rate_hz": rate, "azimuth_steps": steps, "seed": seed, "offsets": label, **r}
                    )
                    rows.append(
                        [
                            f"{rate:g}",
                            steps,
                            seed,
                            label,
                            f"{r['yaw_error_deg']:+.3f}",
                            f"{r['yaw_sigma_deg']:.3f}",
                            f"{z:+.1f}",
                            f"{r['offset_error_ms']:+.2f}",
                            " ".join(f"{k} {e:+.3f}/{sg:.3f}" for k, (e, sg) in r["camera_yaws_deg"].items())
                            or "-",
                            r["status"],
                        ]
                    )
                    print(" ".join(str(v) for v in rows[-1]), flush=True)
    print(
        table(
            [
                "rate Hz",
                "azimuth steps",
                "seed",
                "clock offsets",
                "yaw error deg",
                "sigma deg",
                "error/sigma",
                "offset error ms",
                "cameras' yaw error/sigma deg",
                "status",
            ],
            rows,
            f"re05's yaw after {' + '.join(d['name'] for d in drives)} in the {WORLD}, "
            "every noise source off (the wheels' biases kept)",
        )
    )
    return finish(
        "lidar_sweep",
        {"machine": machine(), "settings": vars(args) | {"work": str(work)}, "cells": cells},
        t_start,
    )


if __name__ == "__main__":
    raise SystemExit(main())
