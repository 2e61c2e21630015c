"""Where the clock offsets' error comes from: the back end, the odometry, or one sensor's data.

Simulates one log of ``bench_real_conditions.py`` (its ``--seed``), measures every sensor with
its clouds moved onto the *true* odometry clock (so the front end sees no offset), and solves with
the default wheel-odometry noise and with its fractions multiplied by ``--noise-scale``. Prints
each sensor's offset error, sigma and the correlation of the offsets (docs/observability.md,
"Known limits"). ``--perfect-odometry`` simulates encoders without noise, quantization or slips;
``--sensors`` solves with a subset of the sensors; ``--no-lidar-kiss-deskew`` measures the LiDAR
without KISS-ICP's own deskew (its poses then stamped at the header); ``--wheel-deskew`` deskews
the sweeps with the wheel odometry through the true extrinsics (as a LiDAR measured again is,
through its solved one: ``frontend.reseed.deskew_with_wheels``).

Usage (from the project root):
    .venv/bin/python bench/probe_clock_offsets.py --seed 2
    .venv/bin/python bench/probe_clock_offsets.py --seed 2 --perfect-odometry --sensors re05
    (the same with --no-lidar-kiss-deskew: the LiDAR without KISS-ICP's own deskew)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_conditions import scenario

from calibtool.config import config_from_dict
from calibtool.pipeline.simulate import simulate_scenario
from calibtool.pipeline.solve import _reassociate, build_problem, measure_logs
from calibtool.result import load_calibration
from calibtool.solver.solve import solve_em

NOISE_FRACTIONS = ("translation_fraction", "lateral_fraction", "rotation_fraction", "rotation_per_metre_rad")
PERFECT_ENCODERS = {"ticks_per_rev": 1 << 24, "increment_noise_frac": 0.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--noise-scale", type=float, default=3.0, help="second solve: fractions times this")
    ap.add_argument("--perfect-odometry", action="store_true", help="no encoder noise, ticks or slips")
    ap.add_argument("--sensors", default="", help="comma-separated subset of the sensors (default: all)")
    ap.add_argument("--no-lidar-kiss-deskew", action="store_true", help="frontend.kiss.lidar.deskew false")
    ap.add_argument(
        "--wheel-deskew",
        action="store_true",
        help="deskew with the wheels, true extrinsics",
    )
    args = ap.parse_args()
    defaults = config_from_dict({}).solver.odometry_noise
    scaled = {k: args.noise_scale * getattr(defaults, k) for k in NOISE_FRACTIONS}
    with tempfile.TemporaryDirectory(prefix="probe_clock_") as tmp:
        spec = scenario(args.seed, False)
        if args.perfect_odometry:
            drive = spec["robot_overrides"]["drive"]
            drive.pop("slip", None)
            drive["encoder"] = dict(PERFECT_ENCODERS)
        log = Path(tmp) / spec["name"]
        simulate_scenario(spec, log)
        truth = load_calibration(f"{log}.truth.yaml")
        true_tau = {n: float(e.time_offset_s or 0.0) for n, e in truth.sensors.items()}
        front = {"frontend": {"kiss": {"lidar": {"deskew": False}}}} if args.no_lidar_kiss_deskew else {}
        deskew = {n: e.T_base_sensor for n, e in truth.sensors.items()} if args.wheel_deskew else None
        logs = measure_logs([log], config_from_dict(front), lambda f, w: None, None, true_tau, 1, deskew)
        if args.sensors:
            keep = set(args.sensors.split(","))
            logs = [replace(m, sensors={k: v for k, v in m.sensors.items() if k in keep}) for m in logs]
        for tag, noise in (("default odometry noise", {}), (f"odometry noise x{args.noise_scale:g}", scaled)):
            cfg = config_from_dict({**front, "solver": {"odometry_noise": noise}})
            problem, indices = build_problem(logs, cfg)
            out = solve_em(problem, _reassociate(indices, cfg))
            names = list(out.sensors)
            idx = [out.calib_param_names.index(f"{n}.time_offset_s") for n in names]
            cov = out.calib_covariance[np.ix_(idx, idx)]
            sig = np.sqrt(np.diag(cov))
            print(f"{tag} (status {out.status})")
            for k, n in enumerate(names):
                err = out.sensors[n].time_offset_s + logs[0].sensors[n].time_shift_s - true_tau[n]
                print(f"  {n:8s} error {1e3 * err:+6.2f} ms  sigma {1e3 * sig[k]:.2f} ms")
            if len(names) > 1:
                corr = cov / np.outer(sig, sig)
                off = corr[np.triu_indices(len(names), 1)]
                print(f"  correlation of the offsets: {off.min():.2f} to {off.max():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
