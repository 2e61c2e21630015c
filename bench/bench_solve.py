"""Performance of ``calibtool solve``: end to end against KISS-ICP, back-end scaling, peak memory.

(a) End to end: ``solve_logs`` on the sample figure-eight (``sample_logs/jeeves_room_fig8``)
    against KISS-ICP alone (``calibtool.frontend.kiss.run_sensor_odometry``, no wheel-odometry
    seeding) over the same clouds, read beforehand with ``calibtool.io.open_log`` so that only the
    registration is timed (the solve's time includes reading the log). gtsam, kiss_icp, open3d and
    scipy.stats are imported before either side is timed. Both sides run ``--rounds`` times (3),
    alternating; medians are reported, with each round's ratio. Reports the ratio (target <= 1.5x),
    frames per second and the real-time factor (log duration / wall time), with the solve's own
    stage times.
(b) Back-end scaling: ``calibtool.solver.solve.solve`` on synthetic problems of 100, 1 000 and
    5 000 keyframes (``_synthetic.py``: a slalom down a corridor of plane landmarks, 1 LiDAR with
    motion factors + 2 RGB-D cameras, planes at every keyframe), with build / optimize / marginals
    (``time_analyse_s``) separately and the growth exponent ``d log t / d log n`` (target: near 1),
    also per LM iteration (the iteration count depends on how far the dead-reckoned start is off).
    The odometry has the scenes' linear and angular scale errors and no curvature bias unless
    ``--curvature-radpm`` is given: with one, the dead-reckoned start bends by that much per metre
    and LM needs many more iterations on long problems (see bench/README.md).
(c) Peak memory: peak RSS (``VmHWM``) of ``solve_logs``, each run in its own subprocess, on
    three simulated logs with the sample logs' sensor settings: the room figure-eight once
    (~35 s), the same motion three times in a row (~105 s, three times the keyframes), and the
    figure-eight once followed by standing still to the same ~105 s (three times the clouds, about
    the same keyframes). Reports MB above the process's RSS after imports and MB per keyframe: if
    memory is bounded by the keyframes, the third log costs about what the first does.

(d) Whole processes against ``kiss_icp_pipeline --topic T LOG`` (KISS-ICP's own pipeline, its
    defaults) on every PointCloud2 topic of the log, one after another: what a user who runs the
    tools the field already has would compare. On the sample figure-eight and on the same scenario
    at the robot's full rates (simulated; ``--no-full`` skips it), ``--peer-rounds`` (3)
    alternating rounds of ``python -m calibtool solve LOG`` (this checkout; with ``--baseline REV``
    also that revision, from ``git archive``), then the peer. Reports medians of wall time, CPU
    time (children included), peak RSS, the real-time factor (cloud span / wall), the median of
    the per-round ratios to the peer, the 1-min load average before each run, and the worst
    extrinsic error against the truth (``calibtool compare``, first round).

Simulated logs go to a temporary directory that is removed. Prints tables, writes
``bench/results/solve.json``. Usage: ``.venv/bin/python bench/bench_solve.py [--sizes 100 1000 5000]
[--curvature-radpm C] [--no-em] [--rounds N] [--skip-e2e] [--skip-scaling] [--skip-memory]
[--skip-peer] [--peer-rounds N] [--no-full] [--baseline REV]``.
(a) and (c) solve with EM, as ``calibtool solve`` does by default.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    ROOT,
    SAMPLE_LOGS,
    current_rss_mb,
    finish,
    machine,
    peak_rss_mb,
    pose_errors,
    status_of,
    table,
)

TARGET_RATIO = 1.5
SIZES = (100, 1000, 5000)
REPEATS = {100: 3}  # other sizes once
SCALING_SEED = 0
MEMORY_SEED = 5
SAMPLE_SCENARIO = ROOT / "configs" / "sim" / "scenarios" / "jeeves_room_fig8.yaml"
FIG8_MOTION = ROOT / "configs" / "sim" / "motions" / "room_fig8.yaml"


# -- (a) end to end against KISS-ICP ---------------------------------------------------------


def end_to_end(log: Path, em: bool, rounds: int = 3) -> dict[str, Any]:
    """``rounds`` alternations of (solve, KISS-ICP alone); medians, and the ratio of each round.

    KISS-ICP's multithreaded registration varies by 10-20 % run to run on this machine, so one
    pair of runs can land on either side of a target; alternating puts both sides under the same
    conditions and the median ratio is reported with the spread of the per-round ratios.
    """
    import gtsam  # noqa: F401  (libraries loaded before either side is timed)
    import kiss_icp.kiss_icp  # noqa: F401
    import open3d  # noqa: F401
    import scipy.stats  # noqa: F401

    from calibtool.config import CalibConfig
    from calibtool.frontend.kiss import run_sensor_odometry
    from calibtool.io import open_log
    from calibtool.model import PointCloud
    from calibtool.pipeline.solve import solve_logs

    cfg = CalibConfig()
    solve_walls: list[float] = []
    kiss_walls: list[float] = []
    per_sensor: list[dict[str, dict[str, Any]]] = []
    result = None
    stamps: list[int] = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        result = solve_logs([log], cfg, em=em)
        solve_walls.append(time.perf_counter() - t0)
        sensors = {name: (s.topic, s.type.value) for name, s in result.sensors.items()}
        with open_log([log]) as lg:
            clouds = {
                name: [r for r in lg.messages(topics=[topic]) if isinstance(r, PointCloud)]
                for name, (topic, _) in sensors.items()
            }
        kiss: dict[str, dict[str, Any]] = {}
        stamps = []
        for name, (_, kind) in sensors.items():
            cl = clouds[name]
            stamps += [c.stamp_ns for c in cl]
            t = time.perf_counter()
            traj = run_sensor_odometry(cl, kind, cfg.frontend)
            wall = time.perf_counter() - t
            kiss[name] = {
                "type": kind,
                "clouds": len(cl),
                "points_per_cloud": float(np.mean([len(c.points_xyz) for c in cl])),
                "wall_s": wall,
                "register_frame_s": float(traj.register_time_s.sum()),
            }
        del clouds
        per_sensor.append(kiss)
        kiss_walls.append(sum(k["wall_s"] for k in kiss.values()))
    assert result is not None
    ratios = [a / b for a, b in zip(solve_walls, kiss_walls, strict=True)]
    solve_wall, kiss_wall = float(np.median(solve_walls)), float(np.median(kiss_walls))
    ratio = float(np.median(ratios))
    duration_s = (max(stamps) - min(stamps)) / 1e9
    n_clouds = sum(k["clouds"] for k in per_sensor[-1].values())
    return {
        "log": str(log.relative_to(ROOT)),
        "em": em,
        "rounds": rounds,
        "log_duration_s": duration_s,
        "clouds": n_clouds,
        "status": status_of(result),
        "solve_wall_s": solve_wall,
        "solve_walls_s": solve_walls,
        "solve_stages_s": {k: v for k, v in result.timing_s.items() if k != "total"},
        "kiss": {
            name: {
                **per_sensor[-1][name],
                "wall_s": float(np.median([k[name]["wall_s"] for k in per_sensor])),
            }
            for name in per_sensor[-1]
        },
        "kiss_wall_s": kiss_wall,
        "kiss_walls_s": kiss_walls,
        "ratios": ratios,
        "ratio": ratio,
        "ratio_target": TARGET_RATIO,
        "ratio_target_met": ratio <= TARGET_RATIO,
        "solve_fps": n_clouds / solve_wall,
        "kiss_fps": n_clouds / kiss_wall,
        "solve_realtime_factor": duration_s / solve_wall,
        "kiss_realtime_factor": duration_s / kiss_wall,
    }


def print_end_to_end(e: dict[str, Any]) -> None:
    rows = [
        [
            f"calibtool solve ({'EM' if e['em'] else '--no-em'})",
            e["solve_wall_s"],
            e["solve_fps"],
            e["solve_realtime_factor"],
            e["ratio"],
        ],
        ["KISS-ICP alone (3 sensors)", e["kiss_wall_s"], e["kiss_fps"], e["kiss_realtime_factor"], 1.0],
    ]
    print(
        table(
            ["", "wall s", "frames/s", "real-time ×", "ratio"],
            rows,
            f"\n(a) {e['log']}: {e['clouds']} clouds over {e['log_duration_s']:.1f} s, status {e['status']} "
            f"(medians of {e['rounds']} rounds)",
        )
    )
    st = e["solve_stages_s"]
    print("solve stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in st.items()))
    print(
        "KISS-ICP per sensor: "
        + ", ".join(
            f"{k} {v['clouds']} clouds × {v['points_per_cloud']:.0f} pts in {v['wall_s']:.2f} s"
            for k, v in e["kiss"].items()
        )
    )
    print(
        f"ratio {e['ratio']:.2f}× (median of {e['rounds']} alternating rounds: "
        + ", ".join(f"{r:.2f}" for r in e["ratios"])
        + f"; target ≤ {TARGET_RATIO}×: {'met' if e['ratio_target_met'] else 'MISSED'})"
    )


# -- (b) back-end scaling ------------------------------------------------------------------


def scaling(sizes: list[int], curvature_radpm: float = 0.0) -> dict[str, Any]:
    from _synthetic import corridor_problem

    from calibtool.solver.solve import solve

    runs = []
    for n in sizes:
        t = time.perf_counter()
        case = corridor_problem(n, seed=SCALING_SEED, curvature_radpm=curvature_radpm)
        gen = time.perf_counter() - t
        reps = []
        for _ in range(REPEATS.get(n, 1)):
            t = time.perf_counter()
            out = solve(case.problem)
            wall = time.perf_counter() - t
            reps.append((wall, out))
        wall, out = min(reps, key=lambda r: r[0])
        d = out.diagnostics
        errs = {k: pose_errors(s.T_base_sensor, case.T_base_sensor_true[k]) for k, s in out.sensors.items()}
        odo_err = {
            k: (100.0 if k.endswith("_scale") else 1.0) * (out.odometry.params[k] - v)
            for k, v in case.odometry_true.items()
        }
        lm = max(int(d.get("lm_iterations", 1)), 1)
        runs.append(
            {
                "keyframes": n,
                "plane_factors": len(case.problem.planes),
                "motion_factors": len(case.problem.motions),
                "landmarks": len(case.problem.landmarks),
                "factors": int(d["n_factors"]),
                "variables": int(d["n_variables"]),
                "generate_s": gen,
                "repeats": len(reps),
                "solve_s": wall,
                "solve_s_all": [r[0] for r in reps],
                "build_s": d.get("time_build_s"),
                "optimize_s": d.get("time_optimize_s"),
                "marginals_s": d.get("time_analyse_s"),
                "lm_iterations": lm,
                "optimize_per_iteration_s": d.get("time_optimize_s", float("nan")) / lm,
                "status": out.status,
                "max_translation_error_mm": max(e[0] for e in errs.values()),
                "max_rotation_error_deg": max(e[1] for e in errs.values()),
                "odometry_error": odo_err,  # scales in %, others in their unit (rad/m)
            }
        )
        print(f"  {n} keyframes: generated in {gen:.1f} s, solved in {wall:.1f} s ({out.status})", flush=True)
    out_d: dict[str, Any] = {"runs": runs, "curvature_radpm": curvature_radpm, "seed": SCALING_SEED}
    if len(runs) >= 2:
        n = np.log([r["keyframes"] for r in runs])
        for key in ("solve_s", "build_s", "optimize_s", "marginals_s", "optimize_per_iteration_s"):
            t = np.log([r[key] for r in runs])
            out_d[f"exponent_{key}"] = float(np.polyfit(n, t, 1)[0])
            out_d[f"pairwise_exponent_{key}"] = [
                float((t[k + 1] - t[k]) / (n[k + 1] - n[k])) for k in range(len(n) - 1)
            ]
    return out_d


def print_scaling(s: dict[str, Any]) -> None:
    rows = [
        [
            r["keyframes"],
            r["factors"],
            r["plane_factors"],
            r["build_s"],
            r["optimize_s"],
            r["lm_iterations"],
            r["optimize_per_iteration_s"],
            r["marginals_s"],
            r["solve_s"],
            1e3 * r["solve_s"] / r["keyframes"],
            f"{r['max_translation_error_mm']:.2f} / {r['max_rotation_error_deg']:.3f}",
            r["status"],
        ]
        for r in s["runs"]
    ]
    heads = [
        "keyframes",
        "factors",
        "planes",
        "build s",
        "optimize s",
        "LM it",
        "s / it",
        "marginals s",
        "total s",
        "ms / kf",
        "max err mm / deg",
        "status",
    ]
    print(table(heads, rows, "\n(b) back end on synthetic corridor problems (best of the repeats)"))
    if "exponent_solve_s" in s:
        print(
            "growth exponent d log t / d log n (fit over all sizes; pairwise): "
            + "; ".join(
                f"{k} {s[f'exponent_{k}']:.2f} ({', '.join(f'{x:.2f}' for x in s[f'pairwise_exponent_{k}'])})"
                for k in ("solve_s", "build_s", "optimize_s", "optimize_per_iteration_s", "marginals_s")
            )
        )


# -- (c) peak memory -----------------------------------------------------------------------


def _child_memory(log: str, em: bool) -> int:
    """Subprocess body: RSS after imports, then solve_logs, then the peak (one JSON line on stdout)."""
    import resource

    import gtsam  # noqa: F401
    import kiss_icp.kiss_icp  # noqa: F401
    import open3d  # noqa: F401

    from calibtool.config import CalibConfig
    from calibtool.pipeline.solve import solve_logs

    base = current_rss_mb()
    base_peak = peak_rss_mb()
    t = time.perf_counter()
    result = solve_logs([Path(log)], CalibConfig(), em=em)
    wall = time.perf_counter() - t
    keyframes = sum(len(tr.stamps_ns) for tr in result.trajectories if tr.label == "optimized")
    print(
        json.dumps(
            {
                "rss_after_imports_mb": base,
                "peak_before_solve_mb": base_peak,
                "peak_rss_mb": peak_rss_mb(),
                "ru_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                "keyframes": keyframes,
                "wall_s": wall,
                "status": status_of(result),
            }
        )
    )
    return 0


def _motion(repeats: int) -> dict[str, Any]:
    m = yaml.safe_load(FIG8_MOTION.read_text())
    m["name"] = f"room_fig8_x{repeats}"
    m["primitives"] = m["primitives"] * repeats
    return m


def memory(work: Path, em: bool) -> dict[str, Any]:
    from calibtool.pipeline.simulate import simulate

    overrides = yaml.safe_load(SAMPLE_SCENARIO.read_text())["robot_overrides"]
    x3 = simulate("room", "jeeves", _motion(3), work / "fig8_x3", seed=MEMORY_SEED, robot_overrides=overrides)
    logs = {
        "fig8 once": simulate(
            "room", "jeeves", _motion(1), work / "fig8_x1", seed=MEMORY_SEED, robot_overrides=overrides
        ),
        "fig8 x3": x3,
        "fig8 once + rest": simulate(
            "room",
            "jeeves",
            _motion(1),
            work / "fig8_rest",
            seed=MEMORY_SEED,
            robot_overrides=overrides,
            duration_s=x3.duration_s,
        ),
    }
    runs = []
    for name, s in logs.items():
        proc = subprocess.run(
            [sys.executable, __file__, "--child-memory", str(s.log_path), *([] if em else ["--no-em"])],
            capture_output=True,
            text=True,
            check=False,
            cwd=ROOT,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"memory run on {name} failed: {proc.stderr.strip()[-2000:]}")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        clouds = sum(v for k, v in s.message_counts.items() if k.endswith("/points"))
        r |= {
            "log": name,
            "duration_s": s.duration_s,
            "clouds": clouds,
            "size_mb": s.size_bytes / 1e6,
            "solve_mb": r["peak_rss_mb"] - r["rss_after_imports_mb"],
        }
        r["mb_per_keyframe"] = r["solve_mb"] / r["keyframes"]
        runs.append(r)
        print(
            f"  {name}: {s.duration_s:.1f} s log, peak {r['peak_rss_mb']:.0f} MB in {r['wall_s']:.1f} s",
            flush=True,
        )
    a, b, c = runs
    return {
        "runs": runs,
        "seed": MEMORY_SEED,
        "em": em,
        "sensor_overrides": overrides,
        "x3_over_once_solve_mb": b["solve_mb"] / a["solve_mb"],
        "rest_over_once_solve_mb": c["solve_mb"] / a["solve_mb"],
        "x3_over_once_keyframes": b["keyframes"] / a["keyframes"],
        "rest_over_once_keyframes": c["keyframes"] / a["keyframes"],
        "rest_over_once_clouds": c["clouds"] / a["clouds"],
    }


def print_memory(m: dict[str, Any]) -> None:
    rows = [
        [
            r["log"],
            r["duration_s"],
            r["clouds"],
            r["keyframes"],
            r["rss_after_imports_mb"],
            r["peak_rss_mb"],
            r["solve_mb"],
            r["mb_per_keyframe"],
            r["wall_s"],
            r["status"],
        ]
        for r in m["runs"]
    ]
    heads = [
        "log",
        "length s",
        "clouds",
        "keyframes",
        "RSS after imports MB",
        "peak RSS MB",
        "solve MB",
        "MB / kf",
        "wall s",
        "status",
    ]
    print(table(heads, rows, "\n(c) peak memory of solve_logs (one subprocess per log)"))
    print(
        f"x3 / once: solve MB ×{m['x3_over_once_solve_mb']:.2f} "
        f"for keyframes ×{m['x3_over_once_keyframes']:.2f}; "
        f"once+rest / once: solve MB ×{m['rest_over_once_solve_mb']:.2f} "
        f"for clouds ×{m['rest_over_once_clouds']:.2f} and keyframes ×{m['rest_over_once_keyframes']:.2f}"
    )


# -- (d) whole processes against kiss_icp_pipeline -------------------------------------------

PEER = "kiss_icp_pipeline"


def _timed(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``cmd`` to its end: wall s, CPU s (user + system, its children included), peak RSS MiB
    (the largest of the process and the children it waited for), exit code, 1-min load before."""
    import os

    load = os.getloadavg()[0]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "wall_s": wall,
        "cpu_s": ru.ru_utime + ru.ru_stime,
        "peak_mib": ru.ru_maxrss / 1024.0,
        "exit": proc.returncode,
        "load_1min": load,
        "stderr_tail": err.strip().splitlines()[-1:] if proc.returncode not in (0, 6) else [],
    }


def _cloud_topics(log: Path) -> tuple[list[str], float, int]:
    """The log's PointCloud2 topics, its length (s, first to last cloud) and its clouds."""
    from calibtool.io import POINTCLOUD2, open_log

    with open_log([log]) as lg:
        topics = sorted(lg.topics_of_type(POINTCLOUD2))
        n, lo, hi = 0, None, None
        for rec in lg.messages(topics=topics):
            n += 1
            lo = rec.stamp_ns if lo is None else min(lo, rec.stamp_ns)
            hi = rec.stamp_ns if hi is None else max(hi, rec.stamp_ns)
    return topics, ((hi or 0) - (lo or 0)) / 1e9, n


def _tree_env(tree: Path) -> dict[str, str]:
    import os

    return {**os.environ, "PYTHONPATH": str(tree)}


def _baseline_tree(rev: str, work: Path) -> Path:
    """The project at ``rev`` (``git archive``) with this checkout's compiled decoder copied in."""
    import shutil

    tree = work / f"rev_{rev}"
    tree.mkdir()
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    for so in (ROOT / "calibtool" / "io").glob("_pointcloud2*.so"):
        shutil.copy(so, tree / "calibtool" / "io" / so.name)
    return tree


def _accuracy(run_dir: Path, truth: Path, env: dict[str, str]) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-m", "calibtool", "compare", str(run_dir), str(truth), "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=True,
    )
    s = json.loads(out.stdout)["summary"]
    return {
        "max_translation_mm": 1e3 * s["max_translation_error_m"],
        "max_rotation_deg": float(np.degrees(s["max_rotation_error_rad"])),
        "outside_3sigma": s["n_outside_3sigma"],
    }


def full_rate_log(work: Path) -> Path:
    """The sample figure-eight's scenario without its ``robot_overrides``: the robot's own rates."""
    scenario = yaml.safe_load(SAMPLE_SCENARIO.read_text())
    scenario.pop("robot_overrides", None)
    scenario["name"] = "jeeves_room_fig8_full"
    scenario["compression_level"] = 1
    path = work / "fig8_full.yaml"
    path.write_text(yaml.safe_dump(scenario))
    log = work / "fig8_full"
    cmd = [sys.executable, "-m", "calibtool", "simulate", "--scenario", str(path), "--out", str(log)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, env=_tree_env(ROOT))
    return log


def against_peer(
    logs: list[tuple[Path, Path | None]], work: Path, rounds: int, baseline: str | None
) -> dict[str, Any]:
    """Per log (and its truth): ``rounds`` alternating rounds of ``calibtool solve`` (this checkout,
    then ``baseline`` when given) and ``kiss_icp_pipeline --topic T LOG`` (its defaults) on each
    cloud topic one after another, every one a whole process; medians and the ratios."""
    peer = Path(sys.executable).with_name(PEER)
    trees = {"calibtool solve": ROOT}
    if baseline:
        trees[f"calibtool solve @{baseline}"] = _baseline_tree(baseline, work)
    out: list[dict[str, Any]] = []
    for log, truth in logs:
        topics, duration_s, clouds = _cloud_topics(log)
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name in [*trees, PEER]}
        accuracy: dict[str, Any] = {}
        for k in range(rounds):
            for name, tree in trees.items():
                run_dir = work / f"run_{len(out)}_{k}_{abs(hash(name))}"
                cmd = [sys.executable, "-m", "calibtool", "solve", str(log), "--out", str(run_dir), "-q"]
                runs[name].append(_timed(cmd, work, _tree_env(tree)))  # not ROOT: -m puts the cwd first
                if k == 0 and truth is not None:
                    accuracy[name] = _accuracy(run_dir, truth, _tree_env(ROOT))
            peer_dir = work / f"peer_{len(out)}_{k}"
            peer_dir.mkdir()
            steps = [_timed([str(peer), "--topic", t, str(log)], peer_dir) for t in topics]
            runs[PEER].append(
                {
                    "wall_s": sum(s["wall_s"] for s in steps),
                    "cpu_s": sum(s["cpu_s"] for s in steps),
                    "peak_mib": max(s["peak_mib"] for s in steps),
                    "exit": max(s["exit"] for s in steps),
                    "load_1min": steps[0]["load_1min"],
                    "stderr_tail": [x for s in steps for x in s["stderr_tail"]],
                }
            )
            print(
                f"  {log.name} round {k + 1}: "
                + ", ".join(f"{n} {r[-1]['wall_s']:.1f} s" for n, r in runs.items()),
                flush=True,
            )
        peer_walls = [r["wall_s"] for r in runs[PEER]]
        rows = {}
        for name, rs in runs.items():
            walls = [r["wall_s"] for r in rs]
            rows[name] = {
                "wall_s": float(np.median(walls)),
                "walls_s": walls,
                "cpu_s": float(np.median([r["cpu_s"] for r in rs])),
                "peak_mib": max(r["peak_mib"] for r in rs),
                "exits": [r["exit"] for r in rs],
                "loads_1min": [r["load_1min"] for r in rs],
                "realtime_factor": duration_s / float(np.median(walls)),
                "ratio_to_peer": float(np.median([w / p for w, p in zip(walls, peer_walls, strict=True)])),
                "errors": [x for r in rs for x in r["stderr_tail"]],
                **({"accuracy": accuracy[name]} if name in accuracy else {}),
            }
        out.append(
            {"log": log.name, "topics": topics, "duration_s": duration_s, "clouds": clouds, "rows": rows}
        )
    return {"rounds": rounds, "baseline": baseline, "logs": out}


def print_against_peer(p: dict[str, Any]) -> None:
    heads = [
        "log / tool",
        "wall s",
        "CPU s",
        "peak MiB",
        "real-time ×",
        "× peer",
        "load",
        "max mm",
        "max deg",
    ]
    rows = []
    for e in p["logs"]:
        rows.append([f"{e['log']} ({e['duration_s']:.0f} s, {e['clouds']} clouds)", *[None] * 8])
        for name, r in e["rows"].items():
            acc = r.get("accuracy", {})
            loads = r["loads_1min"]
            rows.append(
                [
                    f"  {name}",
                    r["wall_s"],
                    r["cpu_s"],
                    r["peak_mib"],
                    r["realtime_factor"],
                    r["ratio_to_peer"],
                    f"{min(loads):.1f}-{max(loads):.1f}",
                    acc.get("max_translation_mm"),
                    acc.get("max_rotation_deg"),
                ]
            )
    print(
        table(
            heads,
            rows,
            f"\n(d) whole processes, medians of {p['rounds']} alternating rounds; × peer: median of the "
            f"per-round ratios to {PEER} (its defaults) on the same topics one after another; load: the "
            "1-min load average before each run; max mm / deg: worst extrinsic error against the truth",
        )
    )
    for e in p["logs"]:
        for name, r in e["rows"].items():
            if r["errors"]:
                print(f"  {e['log']} {name}: {r['errors'][0]}")


# -- main ----------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    ap.add_argument("--curvature-radpm", type=float, default=0.0, help="odometry curvature bias of (b)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating (solve, KISS-ICP) rounds of (a)")
    ap.add_argument("--skip-e2e", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--skip-peer", action="store_true")
    ap.add_argument("--peer-rounds", type=int, default=3, help="alternating rounds of (d)")
    ap.add_argument("--no-full", action="store_true", help="(d) on the sample only, not the full-rate log")
    ap.add_argument("--baseline", metavar="REV", help="(d): also time `calibtool solve` at this revision")
    ap.add_argument(
        "--no-em", action="store_true", help="solve without EM in (a) and (c) (default: EM, as the CLI)"
    )
    ap.add_argument("--child-memory", metavar="LOG", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_memory:
        return _child_memory(args.child_memory, not args.no_em)

    t_start = time.perf_counter()
    out: dict[str, Any] = {"machine_before": machine()}
    if not args.skip_e2e:
        print("(a) end to end on the sample figure-eight ...", flush=True)
        out["end_to_end"] = end_to_end(SAMPLE_LOGS / "jeeves_room_fig8", not args.no_em, args.rounds)
        print_end_to_end(out["end_to_end"])
    if not args.skip_scaling:
        print("\n(b) back-end scaling ...", flush=True)
        out["scaling"] = scaling(sorted(args.sizes), args.curvature_radpm)
        print_scaling(out["scaling"])
    if not args.skip_memory:
        print("\n(c) peak memory ...", flush=True)
        with tempfile.TemporaryDirectory(prefix="bench_solve_") as tmp:
            out["memory"] = memory(Path(tmp), not args.no_em)
        print_memory(out["memory"])
    if not args.skip_peer:
        print(f"\n(d) whole processes against {PEER} ...", flush=True)
        with tempfile.TemporaryDirectory(prefix="bench_solve_") as tmp:
            work = Path(tmp)
            logs: list[tuple[Path, Path | None]] = [
                (SAMPLE_LOGS / "jeeves_room_fig8", SAMPLE_LOGS / "jeeves_room_fig8.truth.yaml")
            ]
            if not args.no_full:
                full = full_rate_log(work)
                logs.append((full, full.with_name(full.name + ".truth.yaml")))
            out["against_peer"] = against_peer(logs, work, args.peer_rounds, args.baseline)
        print_against_peer(out["against_peer"])
    return finish("solve", out, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
