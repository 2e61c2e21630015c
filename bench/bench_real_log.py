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


def solve(log: Path, out: Path) -> dict[str, Any]:
    """``calibtool solve LOG --out OUT`` in a fresh process: exit code, wall time and result.json."""
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "calibtool", "solve", str(log), "--out", str(out), "--quiet"],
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
    args = ap.parse_args()
    if not args.log.exists():
        sys.exit(f"error: {args.log} not found; pass --log PATH.bag")
    t_start = time.perf_counter()
    out: dict[str, Any] = {"machine": machine(), "log": str(args.log), "parts": args.parts, "runs": {}}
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
            runs[name] = solve(log, run)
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
    return finish("real_log", out, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
