"""`calibtool solve` under the conditions of real robots, as a user runs it (whole processes).

Simulated room figure-eights, each with its own seed and, drawn from it: a clock offset per sensor
in [-80, +80] ms, base_link 0 to 0.3 m above the floor (REP-120: base_footprint -> base_link in
/tf_static, odometry for base_footprint), three people walking through the room, three wheel-slip
bursts, 2 % of the clouds and 1 % of the odometry messages lost, and (odd seeds) a LiDAR without
the per-point time field. Each log is solved zero-config by `calibtool solve` in its own process
and compared with its truth. Then:

- the straight sample log must stay `degenerate`, with its exit code;
- the clean figure-eight sample is solved by this code and by a baseline revision (default: the
  last commit before clock offsets were estimated), alternating, to measure the speed change.

Usage (from the project root):
    .venv/bin/python bench/bench_real_conditions.py                  # 4 reduced logs + 1 full resolution
    .venv/bin/python bench/bench_real_conditions.py --seeds 6 --full 0 --baseline none
    .venv/bin/python bench/bench_real_conditions.py --seeds 4 --full 0 --baseline none \
        --offset-ms 100,200 --height-m 0.45          # harder: larger offsets, a taller base
    .venv/bin/python bench/bench_real_conditions.py --seeds 4 --full 0 --baseline none --slips 5,0.4 --crowd 5
Targets (issue "solve on real robots' logs"): LiDAR within 5 mm / 0.1 deg, RGB-D within 1 cm /
0.2 deg, time offsets within 2 ms, truth inside 3 sigma for every parameter, status ok; speed on a
clean log within 10 % of the baseline.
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
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, SAMPLE_LOGS, finish, machine, table

BASELINE = "e0a3316"
REDUCED = {  # the sample logs' rates and resolutions (small logs, quick solves)
    "re05": {"rate_hz": 4.0, "azimuth_steps": 200, "quantum_m": 0.001953125},
    "kinect": {"rate_hz": 5.0, "resolution": [40, 30]},
    "xtion": {"rate_hz": 5.0, "resolution": [32, 24]},
}


@dataclass(frozen=True)
class Harder:
    """Conditions beyond the default draw (``--offset-ms``, ``--height-m``, ``--slips``, ``--crowd``);
    None keeps the default. The logs' names say which were changed."""

    offset_ms: tuple[float, float] | None = None  # |offset| uniform in [lo, hi] ms, random sign
    height_m: float | None = None
    slips: tuple[int, float] | None = None  # bursts, largest fraction
    crowd: int | None = None

    def suffix(self) -> str:
        out = ""
        if self.offset_ms:
            out += f"_off{self.offset_ms[0]:g}-{self.offset_ms[1]:g}ms"
        if self.height_m is not None:
            out += f"_h{self.height_m:g}m"
        if self.slips:
            out += f"_slip{self.slips[0]}x{self.slips[1]:g}"
        if self.crowd is not None:
            out += f"_crowd{self.crowd}"
        return out


def scenario(seed: int, full: bool, harder: Harder = Harder()) -> dict[str, Any]:
    """A figure-eight scenario with the conditions of the module doc, drawn from ``seed``."""
    rng = np.random.default_rng(1000 + seed)
    sensors: dict[str, dict[str, Any]] = {n: ({} if full else dict(v)) for n, v in REDUCED.items()}
    for s in sensors.values():
        s["stamp_error_s"] = round(float(rng.uniform(-0.08, 0.08)), 4)
        s["drop_fraction"] = 0.02
    if harder.offset_ms:
        extra = np.random.default_rng(5000 + seed)
        lo, hi = harder.offset_ms
        for s in sensors.values():
            s["stamp_error_s"] = round(float(extra.choice([-1.0, 1.0]) * extra.uniform(lo, hi)) * 1e-3, 4)
    if seed % 2:
        sensors["re05"]["point_time_field"] = False
    height = round(float(rng.uniform(0.0, 0.3)), 3)
    if harder.height_m is not None:
        height = harder.height_m
    robot: dict[str, Any] = {
        "base_link_height_m": height,
        "drive": {"drop_fraction": 0.01, "slip": {"count": 3, "duration_s": 0.6, "max_frac": 0.3}},
        "sensors": sensors,
    }
    if height > 0:
        robot["footprint_frame"] = "base_footprint"
    if harder.slips:
        robot["drive"]["slip"] = {"count": harder.slips[0], "duration_s": 0.6, "max_frac": harder.slips[1]}
    crowd = {
        "count": 3 if harder.crowd is None else harder.crowd,
        "area": {"min_xy_m": [-3.2, -2.8], "max_xy_m": [3.2, 2.8]},
    }
    return {
        "name": f"fig8_real_{seed}{'_full' if full else ''}{harder.suffix()}",
        "description": "figure-eight with clock offsets, base_link above the floor, people, slips, drops",
        "world": "room",
        "robot": "jeeves",
        "motion": "room_fig8",
        "seed": int(seed),
        "formats": ["mcap"],
        "truth_rate_hz": 50.0,
        "world_overrides": {"crowd": crowd},
        "robot_overrides": robot,
    }


def calibtool(*args: str, pythonpath: str | None = None) -> tuple[int, float]:
    """Run ``python -m calibtool ARGS`` in a fresh process; (exit code, wall seconds)."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "calibtool", *args], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 6, 7):
        sys.stderr.write(proc.stderr)
    return proc.returncode, wall


def judge(run: Path, truth: Path) -> dict[str, Any]:
    """Errors per sensor and the 3-sigma check, from `calibtool compare --json`."""
    proc = subprocess.run(
        [sys.executable, "-m", "calibtool", "compare", str(run), str(truth), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    cmp = json.loads(proc.stdout)
    result = json.loads((run / "result.json").read_text())
    params = {p["parameter"]: p for p in cmp["parameters"]}
    out: dict[str, Any] = {"status": result["status"], "outside_3sigma": [], "sensors": {}}
    out["outside_3sigma"] = [k for k, p in params.items() if p["within_3sigma"] is False]
    for s in cmp["sensors"]:
        name = s["sensor"]
        dt = params.get(f"{name}.time_offset_s")
        out["sensors"][name] = {
            "type": result["sensors"][name]["type"],
            "translation_mm": 1e3 * s["translation_error_m"],
            "rotation_deg": math.degrees(s["rotation_error_rad"]),
            "time_offset_error_ms": None if dt is None else 1e3 * dt["error"],
            "time_offset_true_ms": None if dt is None else 1e3 * dt["truth"],
        }
    out["floor"] = result.get("floor")
    out["error_over_sigma"] = {
        k: p["error"] / p["sigma"] for k, p in params.items() if p["sigma"] and p["sigma"] > 0
    }
    return out


def kind(label: str) -> str:
    """translation, rotation, time offset or odometry, for the error/sigma statistics."""
    owner, name = label.split(".", 1)
    if owner == "odometry":
        return "odometry"
    return {"x": "translation", "y": "translation", "z": "translation", "time_offset_s": "time offset"}.get(
        name, "rotation"
    )


def by_parameter(logs: Iterable[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per parameter label, over the logs: count, mean and RMS of error / sigma."""
    ratios: dict[str, list[float]] = {}
    for j in logs:
        for label, r in j["error_over_sigma"].items():
            ratios.setdefault(label, []).append(r)
    return {
        k: {"n": len(v), "mean": float(np.mean(v)), "rms": float(np.sqrt(np.mean(np.square(v))))}
        for k, v in sorted(ratios.items())
    }


def meets(j: dict[str, Any]) -> bool:
    ok = j["status"] == "ok" and not j["outside_3sigma"]
    for s in j["sensors"].values():
        lim_t, lim_r = (5.0, 0.1) if s["type"] == "lidar" else (10.0, 0.2)
        ok &= s["translation_mm"] <= lim_t and s["rotation_deg"] <= lim_r
        ok &= s["time_offset_error_ms"] is not None and abs(s["time_offset_error_ms"]) <= 2.0
    return bool(ok)


def speed(work: Path, baseline: str, rounds: int) -> dict[str, Any]:
    """Clean figure-eight sample: this code against ``baseline``, alternating, medians."""
    base_tree = work / "baseline"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(base_tree), baseline], check=True
    )
    try:
        for so in (ROOT / "calibtool" / "io").glob("_pointcloud2*.so"):
            shutil.copy(so, base_tree / "calibtool" / "io" / so.name)
        log = SAMPLE_LOGS / "jeeves_room_fig8"
        times: dict[str, list[float]] = {"this": [], "baseline": []}
        for r in range(rounds):
            for who, path in (("this", str(ROOT)), ("baseline", str(base_tree)))[:: 1 if r % 2 == 0 else -1]:
                rc, wall = calibtool(
                    "solve",
                    str(log),
                    "--out",
                    str(work / f"speed_{who}"),
                    "--force",
                    "--quiet",
                    pythonpath=path,
                )
                if rc not in (0, 6):
                    raise SystemExit(f"{who} solve of the clean sample exited {rc}")
                times[who].append(wall)
        med = {k: float(np.median(v)) for k, v in times.items()}
        return {
            "baseline": baseline,
            "rounds": times,
            "median_s": med,
            "ratio": med["this"] / med["baseline"],
        }
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base_tree)], check=False)


def _pair(text: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in text.split(","))
    return lo, hi


def _slips(text: str) -> tuple[int, float]:
    count, frac = _pair(text)
    return int(count), frac


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=4, help="reduced-resolution logs (default 4)")
    ap.add_argument("--full", type=int, default=1, help="full-resolution logs (default 1)")
    ap.add_argument("--baseline", default=BASELINE, help="git revision for the speed check; 'none' skips it")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds of the speed check")
    ap.add_argument("--config", type=Path, help="a config file every solve of the logs is given (--config)")
    ap.add_argument(
        "--work",
        type=Path,
        help="keep the logs and runs here; a log already simulated from the same spec is reused",
    )
    ap.add_argument(
        "--offset-ms", metavar="LO,HI", help="clock offsets of LO to HI ms either way (default: -80..80)"
    )
    ap.add_argument(
        "--height-m", type=float, help="base_link this high above the floor (default: 0 to 0.3 m)"
    )
    ap.add_argument("--slips", metavar="N,FRAC", help="N wheel-slip bursts up to FRAC (default: 3,0.3)")
    ap.add_argument("--crowd", type=int, help="people walking through (default: 3)")
    args = ap.parse_args()
    harder = Harder(
        offset_ms=_pair(args.offset_ms) if args.offset_ms else None,
        height_m=args.height_m,
        slips=_slips(args.slips) if args.slips else None,
        crowd=args.crowd,
    )
    t_start = time.perf_counter()
    out: dict[str, Any] = {"machine": machine(), "logs": {}}
    rows = []
    from calibtool.pipeline.simulate import simulate_scenario

    solve_extra = ["--config", str(args.config.resolve())] if args.config else []
    if args.config:
        out["config"] = args.config.read_text()
    with tempfile.TemporaryDirectory(prefix="bench_real_") as tmp:
        work = Path(tmp) if args.work is None else args.work.resolve()
        work.mkdir(parents=True, exist_ok=True)
        cases = [(s, False) for s in range(args.seeds)] + [(100 + s, True) for s in range(args.full)]
        for seed, full in cases:
            spec = scenario(seed, full, harder)
            log = work / spec["name"]
            spec_file = work / f"{spec['name']}.spec.json"
            if not (log.exists() and spec_file.exists() and json.loads(spec_file.read_text()) == spec):
                print(f"simulating {spec['name']} ...", flush=True)
                simulate_scenario(spec, log, force=True)
                spec_file.write_text(json.dumps(spec))
            run = work / f"{spec['name']}_run"
            shutil.rmtree(run, ignore_errors=True)
            rc, wall = calibtool("solve", str(log), "--out", str(run), "--quiet", *solve_extra)
            j = judge(run, Path(f"{log}.truth.yaml"))
            j.update(exit_code=rc, wall_s=wall, meets_targets=meets(j), spec=spec["robot_overrides"])
            out["logs"][spec["name"]] = j
            for name, s in j["sensors"].items():
                rows.append(
                    [
                        spec["name"],
                        name,
                        f"{s['time_offset_true_ms']:+.1f}",
                        f"{s['time_offset_error_ms']:+.2f}",
                        f"{s['translation_mm']:.2f}",
                        f"{s['rotation_deg']:.3f}",
                        j["status"],
                        rc,
                        len(j["outside_3sigma"]),
                        f"{wall:.0f}",
                    ]
                )
            print(
                f"  {spec['name']}: status {j['status']}, exit {rc}, outside 3 sigma: "
                f"{j['outside_3sigma'] or 'none'}, {wall:.0f} s",
                flush=True,
            )
        straight = SAMPLE_LOGS / "jeeves_room_straight"
        shutil.rmtree(work / "straight_run", ignore_errors=True)
        rc, _ = calibtool(
            "solve", str(straight), "--out", str(work / "straight_run"), "--quiet", *solve_extra
        )
        status = json.loads((work / "straight_run" / "result.json").read_text())["status"]
        out["straight"] = {"status": status, "exit_code": rc}
        if args.baseline != "none":
            out["speed"] = speed(work, args.baseline, args.rounds)
    print(
        table(
            [
                "log",
                "sensor",
                "true dt ms",
                "dt error ms",
                "trans mm",
                "rot deg",
                "status",
                "exit",
                "out 3s",
                "wall s",
            ],
            rows,
            "solve under clock offsets, base_link above the floor, people, slips and lost messages",
        )
    )
    print(
        f"straight sample: status {out['straight']['status']}, exit {out['straight']['exit_code']} "
        "(expected degenerate, 6)"
    )
    if "speed" in out:
        sp = out["speed"]
        print(
            f"clean sample, whole process: {sp['median_s']['this']:.1f} s against "
            f"{sp['median_s']['baseline']:.1f} s at {sp['baseline']}: "
            f"ratio {sp['ratio']:.2f} (target <= 1.10)"
        )
    ratios: dict[str, list[float]] = {}
    for j in out["logs"].values():
        for label, r in j["error_over_sigma"].items():
            ratios.setdefault(kind(label), []).append(r)
    out["rms_error_over_sigma"] = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in ratios.items()}
    print(
        table(
            ["kind", "estimates", "RMS error/sigma", "max |error|/sigma"],
            [
                [k, len(v), f"{out['rms_error_over_sigma'][k]:.2f}", f"{np.max(np.abs(v)):.2f}"]
                for k, v in ratios.items()
            ],
            "are the sigmas honest? (1 = as claimed; < 1 conservative; > 1 optimistic)",
        )
    )
    out["error_over_sigma_by_parameter"] = by_parameter(out["logs"].values())
    print(
        table(
            ["parameter", "estimates", "mean error/sigma", "RMS error/sigma"],
            [
                [k, v["n"], f"{v['mean']:+.2f}", f"{v['rms']:.2f}"]
                for k, v in out["error_over_sigma_by_parameter"].items()
            ],
            "per parameter over the logs: a mean near the RMS is a bias shared by the seeds, not noise",
        )
    )
    met = sum(j["meets_targets"] for j in out["logs"].values())
    print(f"logs meeting every target: {met} of {len(out['logs'])}")
    return finish("real_conditions", out, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
