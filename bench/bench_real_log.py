"""`calibtool solve` on a real robot's log: the whole log and its parts solved apart must agree.

A real log has no truth, so its honesty is measured by self-consistency: the log is cut into
``--parts`` consecutive time slices (ROS 1 bags, every connection and message copied as recorded,
the input never modified), the whole log and each part are solved zero-config by `python -m
calibtool solve` in processes of their own, and every estimated parameter of two parts is compared
against their combined sigma: |a - b| / sqrt(sigma_a^2 + sigma_b^2) within 3 is agreement. Prints
each run's status, exit code and time, and per parameter the whole log's value and sigma, each
part's, and the parts' disagreement in combined sigmas.

Usage (from the project root):
    .venv/bin/python bench/bench_real_log.py        # the shared real log (Hokuyo URG, wheel odometry)
    .venv/bin/python bench/bench_real_log.py --log PATH.bag --parts 3
Target (issue "2D laser scanners ... the first real robot's log"): the halves agree within their
combined 3 sigma.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, finish, machine, table

REAL_LOG = ROOT.parent / "shared" / "data" / "bags" / "zaki0929__bagfiles__2019-jan17-expt08.bag"


def split_bag(src: Path, parts: int, out_dir: Path) -> list[Path]:
    """``parts`` consecutive time slices of the ROS 1 bag ``src``, each a bag of its own."""
    from rosbags.rosbag1 import Reader, Writer

    paths = [out_dir / f"{src.stem}_part{k + 1}of{parts}.bag" for k in range(parts)]
    with Reader(src) as reader:
        t0, t1 = reader.start_time, reader.end_time
        edges = [t0 + (t1 - t0) * k // parts for k in range(parts)] + [t1 + 1]
        for k, path in enumerate(paths):
            with Writer(path) as writer:
                conns = {}
                for c in reader.connections:
                    ext = c.ext
                    conns[c.id] = writer.add_connection(
                        c.topic,
                        c.msgtype,
                        msgdef=c.msgdef.data,
                        md5sum=c.digest,
                        callerid=ext.callerid,
                        latching=ext.latching,
                    )
                for c, t, raw in reader.messages(start=edges[k], stop=edges[k + 1]):
                    writer.write(conns[c.id], t, raw)
    return paths


def solve(log: Path, out: Path, config: Path | None = None) -> dict[str, Any]:
    """``calibtool solve LOG --out OUT [--config FILE]`` in a fresh process: exit code, wall time and
    result.json."""
    t = time.perf_counter()
    extra = [] if config is None else ["--config", str(config)]
    proc = subprocess.run(
        [sys.executable, "-m", "calibtool", "solve", str(log), "--out", str(out), "--quiet", *extra],
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t
    if not (out / "result.json").exists():
        return {"exit": proc.returncode, "wall_s": wall, "error": proc.stderr.strip().splitlines()[-1:]}
    return {"exit": proc.returncode, "wall_s": wall, "result": json.loads((out / "result.json").read_text())}


def estimates(result: dict[str, Any]) -> dict[str, tuple[float, float, str]]:
    """Every estimated parameter: (value, sigma, verdict), values in m, rad, s or unitless."""
    out: dict[str, tuple[float, float, str]] = {}
    for name, s in result["sensors"].items():
        values = dict(zip(("x", "y", "z"), s["translation_m"], strict=True))
        values |= dict(zip(("roll", "pitch", "yaw"), s["rotation_rpy_rad"], strict=True))
        values["time_offset_s"] = s.get("time_offset_s") or 0.0
        for p, verdict in s["observable"].items():
            if verdict != "not_estimated" and p in values:
                out[f"{name}.{p}"] = (float(values[p]), float(s["sigma"][p]), verdict)
    o = result["odometry"]
    for p, verdict in o["observable"].items():
        if verdict != "not_estimated":
            out[f"odometry.{p}"] = (float(o["params"][p]), float(o["sigma"][p]), verdict)
    return out


def _icp_turn_rad(A: Any, B: Any, theta0: float, iterations: int = 30) -> float | None:
    """The turn (rad) that aligns scan B onto scan A (2D point-to-point ICP from ``theta0``)."""
    import numpy as np
    from scipy.spatial import cKDTree

    tree, theta, t = cKDTree(A), theta0, np.zeros(2)
    for _ in range(iterations):
        c, s = math.cos(theta), math.sin(theta)
        Bt = B @ np.array([[c, -s], [s, c]]).T + t
        d, i = tree.query(Bt)
        near = d < 0.2
        if near.sum() < 20:
            return None
        P, Q = Bt[near], A[i[near]]
        pc, qc = P.mean(0), Q.mean(0)
        H = (P - pc).T @ (Q - qc)
        dth = math.atan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
        cd, sd = math.cos(dth), math.sin(dth)
        theta += dth
        t = np.array([[cd, -sd], [sd, cd]]) @ (t - pc) + qc
        if abs(dth) < 1e-6:
            break
    return theta


def turn_lag(log_path: Path) -> dict[str, float] | None:
    """A model-free check of a 2D laser's clock offset: the offset (s) and turn ratio that best match
    the turn between consecutive scans (ICP) with the wheel odometry's heading change over the same
    span, shifted by the offset (grid search over +-0.3 s, at mid-scan); and the turn ratio at that
    offset over the scan pairs that turned (0.02 rad or more) in place (odometry speed under 0.05
    m/s) and while driving. None without a LaserScan and an Odometry topic. No extrinsic enters: a
    planar turn is the same in every frame."""
    import numpy as np

    from calibtool.io import open_log
    from calibtool.io.collect import load_odometry

    log = open_log(log_path)
    scans_t, odoms_t = (
        log.topics_of_type("sensor_msgs/msg/LaserScan"),
        log.topics_of_type("nav_msgs/msg/Odometry"),
    )
    if not scans_t or not odoms_t:
        return None
    odo = load_odometry(log, odoms_t[0])
    q = odo.quats_xyzw
    yaw = np.unwrap(
        np.arctan2(2 * (q[:, 3] * q[:, 2] + q[:, 0] * q[:, 1]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2))
    )
    t_odo = odo.stamps_ns * 1e-9
    scans = []
    for c in log.messages([scans_t[0]]):
        mid = (
            c.stamp_ns
            if c.point_stamps_ns is None
            else 0.5 * (c.point_stamps_ns.min() + c.point_stamps_ns.max())
        )
        scans.append((mid * 1e-9, np.asarray(c.points_xyz[:, :2], float)))
    t_s, d_scan = [], []
    for (ta, A), (tb, B) in itertools.pairwise(scans):
        turn = _icp_turn_rad(A, B, float(np.interp(tb, t_odo, yaw) - np.interp(ta, t_odo, yaw)))
        if turn is not None:
            t_s.append((ta, tb))
            d_scan.append(turn)
    ts, ds = np.asarray(t_s), np.asarray(d_scan)
    best = (math.inf, 0.0, 1.0)
    for lag in np.arange(-0.3, 0.3001, 0.005):
        do = np.interp(ts[:, 1] + lag, t_odo, yaw) - np.interp(ts[:, 0] + lag, t_odo, yaw)
        ratio = float(ds @ do / (do @ do))
        cost = float(np.sum((ds - ratio * do) ** 2))
        if cost < best[0]:
            best = (cost, float(lag), ratio)
    # the turn ratio at that offset, turning in place against turning while driving
    lag = best[1]
    do = np.interp(ts[:, 1] + lag, t_odo, yaw) - np.interp(ts[:, 0] + lag, t_odo, yaw)
    speed = np.linalg.norm(odo.linear_xyz[:, :2], axis=1)
    moving = np.interp(ts.mean(axis=1) + lag, t_odo, speed) >= 0.05
    turning = np.abs(do) >= 0.02
    ratios = {}
    for key, sel in (("turn_ratio_in_place", turning & ~moving), ("turn_ratio_driving", turning & moving)):
        ratios[key] = float(ds[sel] @ do[sel] / (do[sel] @ do[sel])) if sel.sum() >= 5 else math.nan
    return {"time_offset_s": lag, "turn_ratio": best[2], "pairs": len(ds), **ratios}


def shown(label: str, v: float) -> str:
    if label.endswith(("x", "y", "z")) and not label.startswith("odometry"):
        return f"{1e3 * v:.2f} mm"
    if label.endswith(("roll", "pitch", "yaw")):
        return f"{math.degrees(v):.3f} deg"
    if label.endswith("time_offset_s"):
        return f"{1e3 * v:.2f} ms"
    return f"{v:.5f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path, default=REAL_LOG, help="a ROS 1 bag (default: the shared real log)")
    ap.add_argument("--parts", type=int, default=2, help="consecutive slices solved apart (default 2)")
    ap.add_argument("--work", type=Path, default=None, help="keep the parts and run directories here")
    ap.add_argument("--config", type=Path, default=None, help="a solve config for every run (default: none)")
    ap.add_argument(
        "--no-model-free",
        dest="model_free",
        action="store_false",
        help="skip the model-free clock-offset check (consecutive-scan ICP against the wheel heading)",
    )
    args = ap.parse_args()
    if not args.log.exists():
        sys.exit(f"error: {args.log} not found; pass --log PATH.bag")
    t_start = time.perf_counter()
    out: dict[str, Any] = {
        "machine": machine(),
        "log": str(args.log),
        "parts": args.parts,
        "config": None if args.config is None else args.config.read_text(),
        "runs": {},
    }
    with tempfile.TemporaryDirectory(prefix="bench_real_log_") as tmp:
        work = Path(tmp) if args.work is None else args.work
        work.mkdir(parents=True, exist_ok=True)
        logs = {"whole": args.log}
        for k, p in enumerate(split_bag(args.log, args.parts, work)):
            logs[f"part {k + 1}/{args.parts}"] = p
        runs = {}
        for name, log in logs.items():
            print(f"solving {name} ...", flush=True)
            run = work / name.replace(" ", "_").replace("/", "of")
            if run.exists():
                shutil.rmtree(run)
            runs[name] = solve(log, run, args.config)
        checks = {name: turn_lag(log) for name, log in logs.items()} if args.model_free else {}
    rows = []
    for name, r in runs.items():
        status = r["result"]["status"] if "result" in r else f"error: {' '.join(r['error'])}"
        rows.append([name, status, str(r["exit"]), f"{r['wall_s']:.0f}"])
        out["runs"][name] = {k: v for k, v in r.items() if k != "result"} | {"status": status}
    print(table(["log", "status", "exit", "wall s"], rows, "solves"))
    est = {n: estimates(r["result"]) for n, r in runs.items() if "result" in r}
    parts = [n for n in est if n != "whole"]
    labels = list(est.get("whole", est[parts[0]] if parts else {}))
    rows, worst = [], 0.0
    for label in labels:
        row = [label]
        for n in est:
            v = est[n].get(label)
            row.append("-" if v is None else f"{shown(label, v[0])} +- {shown(label, v[1])} ({v[2]})")
        z = []
        for a, b in itertools.combinations(parts, 2):
            va, vb = est[a].get(label), est[b].get(label)
            if va and vb:
                z.append(abs(va[0] - vb[0]) / math.hypot(va[1], vb[1]))
        worst = max([worst, *z])
        row.append(" ".join(f"{x:.2f}" for x in z) or "-")
        rows.append(row)
        out.setdefault("parameters", {})[label] = {
            "estimates": {n: est[n].get(label) for n in est},
            "parts_disagreement_sigma": z,
        }
    title = "the parts against each other (|a - b| / combined sigma; 3 = the limit)"
    print(table(["parameter", *est, "parts |d|/sigma"], rows, title))
    agree = bool(parts) and worst <= 3.0
    out["worst_disagreement_sigma"] = worst
    out["parts_agree_within_3_sigma"] = agree
    print(f"parts agree within 3 combined sigma: {'yes' if agree else 'no'} (worst {worst:.2f})")
    rows = []
    for name, check in checks.items():
        if check is None:
            continue
        solved = [
            f"{shown(k, v[0])} +- {shown(k, v[1])}"
            for k, v in est.get(name, {}).items()
            if k.endswith("time_offset_s")
        ]
        rows.append(
            [
                name,
                f"{1e3 * check['time_offset_s']:.0f} ms",
                f"{check['turn_ratio']:.3f}",
                f"{check['turn_ratio_in_place']:.3f}",
                f"{check['turn_ratio_driving']:.3f}",
                str(check["pairs"]),
                " ".join(solved),
            ]
        )
        out["runs"][name]["model_free"] = check
    if rows:
        title = "model-free check: the scans' turns (consecutive-scan ICP) against the wheels' heading"
        print(
            table(
                [
                    "log",
                    "clock offset",
                    "turn ratio",
                    "in place",
                    "driving",
                    "scan pairs",
                    "solved clock offset",
                ],
                rows,
                title,
            )
        )
    return finish("real_log" if args.config is None else f"real_log_{args.config.stem}", out, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
