"""Where the clock offsets' error comes from: the back end alone, and its odometry noise.

Simulates one log of ``bench_real_conditions.py`` (its ``--seed``), measures every sensor with
its clouds moved onto the *true* odometry clock (so the front end sees no offset), and solves with
the default wheel-odometry noise and with it tripled. Prints each sensor's offset error, sigma
and the correlation of the offsets (docs/observability.md, "Known limits").

Usage (from the project root): ``.venv/bin/python bench/probe_clock_offsets.py --seed 2``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_conditions import scenario

from calibtool.config import config_from_dict
from calibtool.pipeline.simulate import simulate_scenario
from calibtool.pipeline.solve import _reassociate, build_problem, measure_logs
from calibtool.result import load_calibration
from calibtool.solver.solve import solve_em

NOISE_X3 = {
    "translation_fraction": 0.03,
    "lateral_fraction": 0.006,
    "rotation_fraction": 0.03,
    "rotation_per_metre_rad": 0.006,
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="probe_clock_") as tmp:
        spec = scenario(args.seed, False)
        log = Path(tmp) / spec["name"]
        simulate_scenario(spec, log)
        truth = load_calibration(f"{log}.truth.yaml")
        true_tau = {n: float(e.time_offset_s or 0.0) for n, e in truth.sensors.items()}
        logs = measure_logs([log], config_from_dict({}), lambda f, w: None, None, true_tau)
        for tag, noise in (("default odometry noise", {}), ("odometry noise x3", NOISE_X3)):
            cfg = config_from_dict({"solver": {"odometry_noise": noise}})
            problem, indices = build_problem(logs, cfg)
            out = solve_em(problem, _reassociate(indices, cfg))
            names = list(out.sensors)
            idx = [out.calib_param_names.index(f"{n}.time_offset_s") for n in names]
            cov = out.calib_covariance[np.ix_(idx, idx)]
            sig = np.sqrt(np.diag(cov))
            corr = cov / np.outer(sig, sig)
            print(tag)
            for k, n in enumerate(names):
                err = out.sensors[n].time_offset_s + logs[0].sensors[n].time_shift_s - true_tau[n]
                print(f"  {n:8s} error {1e3 * err:+6.2f} ms  sigma {1e3 * sig[k]:.2f} ms")
            off = corr[np.triu_indices(len(names), 1)]
            print(f"  correlation of the offsets: {off.min():.2f} to {off.max():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
