"""Benchmark of ``calibtool simulate``: real-time factor of the default Jeeves setup.

Runs the default robot (``jeeves``: RE05 LiDAR 16 x 900 at 10 Hz, Kinect 80 x 60 and Xtion 64 x 48
at 8 Hz, odometry at 50 Hz) in the ``room`` on the ``room_fig8`` motion (about 35 s), once per
format, and reports simulated seconds per wall-clock second. Target: >= 10x.

Usage: ``.venv/bin/python bench/bench_sim.py [--formats mcap bag db3] [--repeats 3]``.
Writes ``bench/results/sim.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

from calibtool.pipeline.simulate import simulate
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world

RESULTS = Path(__file__).resolve().parent / "results" / "sim.json"
TARGET_RTF = 10.0


def _one(fmt: str, out_dir: Path, seed: int) -> dict[str, float | int | str]:
    out = out_dir / f"bench_{fmt}_{seed}"
    s = simulate("room", "jeeves", "room_fig8", out, fmt=fmt, seed=seed)  # type: ignore[arg-type]
    points = sum(s.points_per_sensor.values())
    return {
        "format": fmt,
        "sim_s": round(s.duration_s, 3),
        "wall_s": round(s.wall_time_s, 3),
        "rtf": round(s.realtime_factor, 2),
        "cpu_s": round(s.cpu_time_s, 3),
        "rtf_cpu": round(s.duration_s / s.cpu_time_s, 2),
        "size_mb": round(s.size_bytes / 1e6, 2),
        "points": points,
        "points_per_wall_s": round(points / s.wall_time_s),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formats", nargs="+", default=["mcap", "bag", "db3"], choices=["mcap", "bag", "db3"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    load_before = os.getloadavg()[0]
    t = time.perf_counter()
    prepare(load_world("room"), load_robot("jeeves"), load_motion("room_fig8"), seed=0)
    prepare_s = time.perf_counter() - t

    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        for fmt in args.formats:
            for k in range(args.repeats):
                r = _one(fmt, Path(tmp), seed=k)
                runs.append(r)
                print(
                    f"{fmt:5s} run {k}: {r['sim_s']:.1f} s simulated in {r['wall_s']:.2f} s"
                    f" -> {r['rtf']:.1f}x real time ({r['rtf_cpu']:.1f}x per CPU second),"
                    f" {r['size_mb']} MB, {r['points_per_wall_s']:,} points/s, load {os.getloadavg()[0]:.1f}"
                )
    summary = {}
    for fmt in args.formats:
        rtfs = [float(r["rtf"]) for r in runs if r["format"] == fmt]
        cpu = [float(r["rtf_cpu"]) for r in runs if r["format"] == fmt]
        summary[fmt] = {
            "rtf_median": round(statistics.median(rtfs), 2),
            "rtf_min": round(min(rtfs), 2),
            "rtf_max": round(max(rtfs), 2),
            "rtf_cpu_median": round(statistics.median(cpu), 2),
        }
        print(
            f"{fmt:5s} median {summary[fmt]['rtf_median']:.1f}x real time"
            f" (min {summary[fmt]['rtf_min']:.1f}x, max {summary[fmt]['rtf_max']:.1f}x;"
            f" {summary[fmt]['rtf_cpu_median']:.1f}x per CPU second; target >= {TARGET_RTF:.0f}x)"
        )
    doc = {
        "benchmark": "simulate room / jeeves (default sensors) / room_fig8",
        "target_rtf": TARGET_RTF,
        "prepare_s": round(prepare_s, 3),
        "load_average_1min_before": round(load_before, 2),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
        "summary": summary,
        "runs": runs,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "open3d": version("open3d-cpu") if _has("open3d-cpu") else version("open3d"),
            "rosbags": version("rosbags"),
            "numpy": version("numpy"),
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {RESULTS}")
    return 0 if all(v["rtf_median"] >= TARGET_RTF for v in summary.values()) else 1


def _has(dist: str) -> bool:
    try:
        version(dist)
    except Exception:
        return False
    return True


if __name__ == "__main__":
    raise SystemExit(main())
