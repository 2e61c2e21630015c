"""Accuracy of ``calibtool solve`` on simulated logs with known truth, against two baselines.

(a) Room figure-eight, starting from the logs' ``/tf_static`` guesses: the committed sample
    (``sample_logs/jeeves_room_fig8``, reduced sensors) and a freshly simulated full-resolution log
    (default ``jeeves`` robot, ``room`` world, ``room_fig8`` motion, seed ``FULL_SEED``), each with
    EM (``calibtool solve``'s default) and without (``--no-em``). Per sensor: translation error (mm)
    and rotation error (deg); per parameter: error, reported sigma and whether the truth lies within
    3 sigma (``calibtool compare``); odometry scale errors in % (the ``twist_scale`` result against
    the truth's ``odometry.equivalent.twist_scale``); status. Targets: every RGB-D extrinsic within
    1 cm and 0.2 deg, the LiDAR within 5 mm and 0.1 deg, odometry scales within 0.2 %, the truth
    inside 3 sigma for every parameter, status ``ok``.
(b) Straight-line sample log (``sample_logs/jeeves_room_straight``), with and without EM: which
    parameters come out weak or unobservable, the status (target ``degenerate``), and whether any
    parameter reported observable is off by more than 3 sigma (target: none).
(c) Baselines in the same table: the nominal ``/tf_static`` values; OpenCV ``cv2.calibrateHandEye``
    (Park, Daniilidis) on the same KISS-ICP motions against wheel odometry (pairs cut as the front
    end's initialization cuts them, every pair, no gating); and, for reference, the front end's own
    planar-aware initialization (the solve's starting point and prior mean).
(d) EM against no EM on the sample figure-eight from the ``/tf_static`` start and from a start
    ``PERTURB_TRANSLATION_M`` / ``PERTURB_ROTATION_DEG`` off the truth (seeded random direction
    and axis per sensor, given in the config as ``initial_guess: {source: given}``): errors, EM
    rounds, solve time (and the same on the full-resolution log from ``/tf_static``).

The front end runs once per (log, config) and is shared by the runs with and without EM and by
the baselines (``_common.reuse_front_end``). Simulated logs and result files go to a temporary
directory that is removed. Prints tables, writes ``bench/results/accuracy.json``; exit code 0
even when targets are missed (the JSON and the tables say which).

Usage: ``.venv/bin/python bench/bench_accuracy.py [--quick]`` (``--quick``: sample logs only,
no full-resolution simulation and no EM).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    SAMPLE_LOGS,
    compare_with_truth,
    finish,
    machine,
    pose_errors,
    reuse_front_end,
    status_of,
    table,
)

from calibtool.config import CalibConfig, config_from_dict
from calibtool.frontend.handeye import opencv_hand_eye
from calibtool.frontend.motion import make_motion_pairs
from calibtool.geometry import PARAM_NAMES_6DOF, vec6_from_T, wrap_angle_rad, xyz_rpy_from_T
from calibtool.result import display_value, load_calibration

FULL_SEED = 11
PERTURB_SEED = 20
PERTURB_TRANSLATION_M = 0.20
PERTURB_ROTATION_DEG = 10.0
#: sensor name -> (topic, type) of the Jeeves logs (frame ids come from the truth file)
TOPICS = {
    "re05": ("/re05/points", "lidar"),
    "kinect": ("/kinect/depth/points", "rgbd"),
    "xtion": ("/xtion/depth/points", "rgbd"),
}
TARGETS = {
    "lidar": {"translation_mm": 5.0, "rotation_deg": 0.1},
    "rgbd": {"translation_mm": 10.0, "rotation_deg": 0.2},
    "odometry_scale_pct": 0.2,
}
OPENCV_METHODS = ("park", "daniilidis")
#: odometry parameters whose errors are reported in % and held to the scale target
SCALE_LABELS = ("odometry.linear_scale", "odometry.angular_scale")


# -- one solve, judged against the truth ---------------------------------------------------


def solve_and_judge(
    log: Path,
    truth_path: Path,
    cfg: CalibConfig,
    *,
    em: bool,
    work: Path,
    tag: str,
    counts: dict[str, int] | None = None,
) -> dict[str, Any]:
    """``solve_logs`` on one log, compared with its truth parameter by parameter.

    counts: the counters of :func:`_common.reuse_front_end`, to record whether the front end ran.
    """
    from calibtool.pipeline.solve import solve_logs

    reused_before = None if counts is None else counts["reused"]
    t0 = time.perf_counter()
    result = solve_logs([log], cfg, em=em)
    wall = time.perf_counter() - t0
    reused = None if counts is None else counts["reused"] > reused_before
    cmp = compare_with_truth(result, truth_path, work, tag)
    truth = load_calibration(truth_path)
    sensors = {}
    for s in cmp.sensors:
        kind = TOPICS[s.sensor][1]
        sensors[s.sensor] = {
            "type": kind,
            "translation_error_mm": 1e3 * s.translation_error_m,
            "rotation_error_deg": math.degrees(s.rotation_error_rad),
        }
    params = [_param_row(p) for p in cmp.params]
    odo = {p["parameter"].split(".")[1]: p["error"] for p in params if p["parameter"] in SCALE_LABELS}
    em_rounds = [c for c in result.convergence if c.get("kind") == "em"]
    lm_steps = [c for c in result.convergence if c.get("kind", "lm") == "lm"]
    run = {
        "log": tag,
        "em": em,
        "status": status_of(result),
        "sensors": sensors,
        "odometry_error_pct": odo,
        "parameters": params,
        "all_within_3sigma": cmp.summary()["all_within_3sigma"],
        "n_outside_3sigma": cmp.summary()["n_outside_3sigma"],
        "worst_in_sigma": cmp.summary()["worst_in_sigma"],
        "em_rounds": max(len(em_rounds) - 1, 0) if em else None,
        "association_changes": [c.get("association_changes") for c in em_rounds[1:]] if em else None,
        "lm_iterations": None if em else max((int(c.get("iteration", 0)) for c in lm_steps), default=0),
        "timing_s": {**result.timing_s, "wall": wall},
        "frontend_reused": reused,
        "unobservable_directions": list(result.unobservable_directions),
        "truth_odometry": truth.odometry_in("twist_scale").params
        if truth.odometry_in("twist_scale")
        else None,
    }
    run["targets"] = judge(run)
    return run


def _param_row(p: Any) -> dict[str, Any]:
    """One compared parameter in display units: mm, deg, deg/m (``calibtool compare``'s), % for scales."""
    if p.label in SCALE_LABELS:
        scale, unit = 100.0, "%"
    else:
        scale, unit = display_value(1.0, p.unit)  # linear: mm per m, deg per rad, deg/m per rad/m
    value_scale = 1.0 if unit == "%" else scale  # scales are shown as values, their errors in %
    return {
        "parameter": p.label,
        "unit": unit,
        "estimate": p.estimate * value_scale,
        "truth": p.truth * value_scale,
        "error": p.error * scale,
        "sigma": None if p.sigma is None else p.sigma * scale,
        "error_over_sigma": None if not p.sigma else abs(p.error) / p.sigma,
        "within_3sigma": p.within_3sigma,
        "verdict": p.observable,
    }


def judge(run: dict[str, Any]) -> dict[str, Any]:
    """Which of the figure-eight targets a run meets (see the module docstring)."""
    out: dict[str, Any] = {}
    for name, s in run["sensors"].items():
        t = TARGETS[s["type"]]
        out[f"{name}.translation"] = s["translation_error_mm"] <= t["translation_mm"]
        out[f"{name}.rotation"] = s["rotation_error_deg"] <= t["rotation_deg"]
    for k, v in run["odometry_error_pct"].items():
        out[f"odometry.{k}"] = abs(v) <= TARGETS["odometry_scale_pct"]
    out["all_within_3sigma"] = bool(run["all_within_3sigma"])
    out["status_ok"] = run["status"] == "ok"
    out["all_met"] = all(out.values())
    return out


# -- baselines on the same front end -------------------------------------------------------


def baselines(log: Path, truth_path: Path, cfg: CalibConfig) -> dict[str, dict[str, Any]]:
    """Nominal /tf_static, OpenCV hand-eye on the KISS-ICP motions, and the front end's initialization."""
    import calibtool.pipeline.solve as solve_mod

    truth = load_calibration(truth_path)
    (m,) = solve_mod.measure_logs([log], cfg)  # reused from the solve (reuse_front_end)
    hs = cfg.frontend.handeye
    rows: dict[str, dict[str, Any]] = {"nominal /tf_static": {}, "front-end init (planar)": {}}
    rows |= {f"OpenCV {k.capitalize()} (KISS motions)": {} for k in OPENCV_METHODS}
    for name, s in m.sensors.items():
        T_true = truth.sensors[name].T_base_sensor
        rows["nominal /tf_static"][name] = _errors(s.setup.T_base_sensor_init, T_true)
        rows["front-end init (planar)"][name] = _errors(s.T_base_sensor_start, T_true)
        traj = s.trajectory
        for method in OPENCV_METHODS:
            key = f"OpenCV {method.capitalize()} (KISS motions)"
            if traj is None or len(traj) < 3:
                rows[key][name] = {"failure": "no sensor odometry"}
                continue
            ok = m.odometry.contains(traj.stamps_ns)
            stamps = traj.stamps_ns[ok]
            Tb = m.odometry.pose_function()(stamps)
            pairs = make_motion_pairs(
                stamps, Tb, traj.T_first_sensor[ok], hs.pair_baseline_s, hs.pair_stride_s
            )
            he = opencv_hand_eye(pairs.T_base_pairs, pairs.T_sensor_pairs, method)
            rows[key][name] = _errors(he.T_base_sensor, T_true) | {
                "failure": he.failure,
                "n_pairs": len(pairs),
            }
    return rows


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> dict[str, Any]:
    dt_mm, dr_deg = pose_errors(T_est, T_true)
    out: dict[str, Any] = {"translation_error_mm": dt_mm, "rotation_error_deg": dr_deg}
    if np.all(np.isfinite(T_est)):
        d = vec6_from_T(T_est) - vec6_from_T(T_true)
        d[3:] = wrap_angle_rad(d[3:])
        out["param_error"] = dict(zip(PARAM_NAMES_6DOF, [*(1e3 * d[:3]), *np.degrees(d[3:])], strict=True))
    return out


# -- configs ---------------------------------------------------------------------------------


def perturbed_config(truth_path: Path, seed: int) -> tuple[CalibConfig, dict[str, dict[str, Any]]]:
    """Config starting every sensor at the truth moved by 20 cm and turned by 10 deg (seeded)."""
    truth = load_calibration(truth_path)
    rng = np.random.default_rng(seed)
    sensors, starts = [], {}
    for name in sorted(truth.sensors):
        e = truth.sensors[name]
        u = rng.normal(size=3)
        a = rng.normal(size=3)
        T = np.array(e.T_base_sensor, float)
        T[:3, :3] = (
            Rotation.from_rotvec(math.radians(PERTURB_ROTATION_DEG) * a / np.linalg.norm(a)).as_matrix()
            @ T[:3, :3]
        )
        T[:3, 3] += PERTURB_TRANSLATION_M * u / np.linalg.norm(u)
        t, rpy = xyz_rpy_from_T(T)
        topic, kind = TOPICS[name]
        sensors.append(
            {
                "name": name,
                "topic": topic,
                "type": kind,
                "frame_id": e.frame_id,
                "initial_guess": {
                    "source": "given",
                    "translation_m": t.tolist(),
                    "rotation_rpy_rad": rpy.tolist(),
                },
            }
        )
        starts[name] = _errors(T, e.T_base_sensor)
    return config_from_dict({"sensors": sensors}, "bench perturbed start"), starts


# -- printing --------------------------------------------------------------------------------


def _pair(e: dict[str, Any] | None) -> str:
    if e is None:
        return "-"
    if e.get("failure") and not math.isfinite(e.get("translation_error_mm", float("nan"))):
        return "failed"
    return f"{e['translation_error_mm']:8.1f} / {e['rotation_error_deg']:6.3f}"


def print_overview(logs: dict[str, dict[str, Any]]) -> None:
    """One table: per log and method, per sensor translation mm / rotation deg, odometry %, status."""
    names = ["re05", "kinect", "xtion"]
    rows = []
    for log, d in logs.items():
        for method, per in d.get("baselines", {}).items():
            rows.append([log, method, *(_pair(per.get(n)) for n in names), "-", "-", "-", "-"])
        for run in d.get("runs", []):
            label = (
                "calibtool solve"
                + (" (--em, default)" if run["em"] else " --no-em")
                + (" [perturbed start]" if run.get("start") == "perturbed" else "")
            )
            odo = run["odometry_error_pct"]
            rows.append(
                [
                    log,
                    label,
                    *(_pair(run["sensors"].get(n)) for n in names),
                    f"{odo.get('linear_scale', float('nan')):+.3f}",
                    f"{odo.get('angular_scale', float('nan')):+.3f}",
                    f"{run['n_outside_3sigma']}",
                    run["status"],
                ]
            )
    heads = ["log", "method", *(f"{n} mm / deg" for n in names), "lin %", "ang %", ">3σ", "status"]
    print(
        table(
            heads,
            rows,
            "\nExtrinsic errors against truth (translation mm / rotation deg), odometry scale errors",
        )
    )


def print_parameters(run: dict[str, Any]) -> None:
    rows = [
        [
            p["parameter"],
            f"{p['error']:+.3f} {p['unit']}",
            "-" if p["sigma"] is None else f"{p['sigma']:.3f} {p['unit']}",
            "-" if p["error_over_sigma"] is None else f"{p['error_over_sigma']:.2f}",
            p["within_3sigma"],
            p["verdict"] or "-",
        ]
        for p in run["parameters"]
    ]
    mode = "EM" if run["em"] else "no EM"
    title = f"\n{run['log']} ({mode}, start {run.get('start', 'tf_static')}): status {run['status']}"
    print(table(["parameter", "error", "sigma", "|err|/σ", "≤3σ", "verdict"], rows, title))


def print_targets(run: dict[str, Any]) -> None:
    t = run["targets"]
    missed = [k for k, v in t.items() if k != "all_met" and not v]
    verdict = "all met" if t["all_met"] else "MISSED: " + ", ".join(missed)
    mode = " EM" if run["em"] else ""
    print(f"targets for {run['log']}{mode} (start {run.get('start', 'tf_static')}): {verdict}")


def straight_summary(run: dict[str, Any]) -> dict[str, Any]:
    flagged = {p["parameter"]: p["verdict"] for p in run["parameters"] if p["verdict"] != "observable"}
    bad = [
        p["parameter"]
        for p in run["parameters"]
        if p["verdict"] == "observable" and p["within_3sigma"] is False
    ]
    outside_any = [p["parameter"] for p in run["parameters"] if p["within_3sigma"] is False]
    return {
        "status": run["status"],
        "status_target_met": run["status"] == "degenerate",
        "flagged": flagged,
        "observable_outside_3sigma": bad,
        "no_observable_outside_3sigma": not bad,
        "flagged_outside_3sigma": [p for p in outside_any if p not in bad],
    }


def print_em(em: list[dict[str, Any]]) -> None:
    rows = []
    for r in em:
        s = r["sensors"]
        rows.append(
            [
                f"{r['log']} / {r['start']}",
                "yes" if r["em"] else "no",
                max(v["translation_error_mm"] for v in s.values()),
                max(v["rotation_error_deg"] for v in s.values()),
                max(abs(v) for v in r["odometry_error_pct"].values()),
                r["n_outside_3sigma"],
                "-" if r["em_rounds"] is None else r["em_rounds"],
                "-" if r["lm_iterations"] is None else r["lm_iterations"],
                r["timing_s"]["solve"],
                r["status"],
            ]
        )
    heads = [
        "log / start",
        "EM",
        "max mm",
        "max deg",
        "max odo %",
        ">3σ",
        "EM rounds",
        "LM iterations",
        "solve s",
        "status",
    ]
    print(table(heads, rows, "\nEM against no EM (same front end per start)"))


# -- main ----------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="sample logs only, no full-resolution log, no EM")
    args = ap.parse_args()

    t_start = time.perf_counter()
    info = machine()
    cfg = CalibConfig()
    fig8 = SAMPLE_LOGS / "jeeves_room_fig8"
    straight = SAMPLE_LOGS / "jeeves_room_straight"
    out: dict[str, Any] = {"machine_before": info, "targets": TARGETS, "logs": {}}
    em_runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_accuracy_") as tmp, reuse_front_end() as fe_counts:
        work = Path(tmp)
        logs: dict[str, tuple[Path, Path]] = {
            "fig8 sample": (fig8, SAMPLE_LOGS / "jeeves_room_fig8.truth.yaml")
        }
        if not args.quick:
            from calibtool.pipeline.simulate import simulate

            t = time.perf_counter()
            s = simulate("room", "jeeves", "room_fig8", work / "fig8_full", fmt="mcap", seed=FULL_SEED)
            print(
                f"simulated full-resolution fig8 (seed {FULL_SEED}): {s.duration_s:.1f} s, "
                f"{s.size_bytes / 1e6:.1f} MB in {time.perf_counter() - t:.1f} s"
            )
            logs["fig8 full-res"] = (s.log_path, s.truth_path)
            out["full_resolution_log"] = {
                "seed": FULL_SEED,
                "duration_s": s.duration_s,
                "size_mb": s.size_bytes / 1e6,
                "messages": s.message_counts,
            }
        for name, (log, truth) in logs.items():
            tag = name.replace(" ", "_")
            runs = [solve_and_judge(log, truth, cfg, em=False, work=work, counts=fe_counts, tag=tag)]
            print(f"{name}: solved in {runs[-1]['timing_s']['wall']:.1f} s, status {runs[-1]['status']}")
            if not args.quick:
                runs.append(
                    solve_and_judge(log, truth, cfg, em=True, work=work, counts=fe_counts, tag=tag + "_em")
                )
                print(f"{name}: solved with EM in {runs[-1]['timing_s']['wall']:.1f} s")
            for r in runs:
                r["start"] = "tf_static"
            out["logs"][name] = {"runs": runs, "baselines": baselines(log, truth, cfg)}
        if not args.quick:
            log, truth = logs["fig8 sample"]
            pcfg, starts = perturbed_config(truth, PERTURB_SEED)
            pruns = []
            for em in (False, True):
                r = solve_and_judge(
                    log,
                    truth,
                    pcfg,
                    em=em,
                    work=work,
                    counts=fe_counts,
                    tag="fig8_sample_perturbed" + ("_em" if em else ""),
                )
                r["start"] = "perturbed"
                pruns.append(r)
                print(f"fig8 sample, perturbed start{' EM' if em else ''}: {r['timing_s']['wall']:.1f} s")
            out["logs"]["fig8 sample"]["runs"] += pruns
            out["perturbed_start"] = {
                "seed": PERTURB_SEED,
                "translation_m": PERTURB_TRANSLATION_M,
                "rotation_deg": PERTURB_ROTATION_DEG,
                "start_errors": starts,
            }
            for name in logs:
                em_runs += [r for r in out["logs"][name]["runs"]]
        sruns = []
        for em in (False,) if args.quick else (False, True):
            srun = solve_and_judge(
                straight,
                SAMPLE_LOGS / "jeeves_room_straight.truth.yaml",
                cfg,
                em=em,
                work=work,
                counts=fe_counts,
                tag="straight_sample" + ("_em" if em else ""),
            )
            srun["start"] = "tf_static"
            sruns.append(srun)
        out["logs"]["straight sample"] = {"runs": sruns, "baselines": {}}
        out["straight"] = {("em" if r["em"] else "no_em"): straight_summary(r) for r in sruns}
        out["front_end_runs"] = dict(fe_counts)

    print_overview(out["logs"])
    for name, d in out["logs"].items():
        for r in d["runs"]:
            r["log"] = name
            print_parameters(r)
            if name.startswith("fig8"):
                print_targets(r)
    if em_runs:
        print_em(em_runs)
        if "perturbed_start" in out:
            ps = out["perturbed_start"]["start_errors"]
            print("perturbed start errors (mm / deg): " + ", ".join(f"{k} {_pair(v)}" for k, v in ps.items()))
    met = {True: "met", False: "MISSED"}
    for mode, st in out["straight"].items():
        flagged = ", ".join(f"{k} {v}" for k, v in st["flagged"].items()) or "none"
        status_met = met[st["status_target_met"]]
        print(f"\nstraight sample ({mode}): status {st['status']} (target degenerate: {status_met})")
        print(f"  flagged weak / unobservable: {flagged}")
        print(
            f"  observable parameters outside 3σ: {', '.join(st['observable_outside_3sigma']) or 'none'} "
            f"(target none: {met[st['no_observable_outside_3sigma']]})"
        )
        outside = ", ".join(st["flagged_outside_3sigma"]) or "none"
        print(f"  weak / unobservable parameters outside 3σ: {outside}")
    return finish("accuracy", out, t_start)


if __name__ == "__main__":
    raise SystemExit(main())
