"""Turns optimized GTSAM values into the numpy records of ``results.py``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import gtsam
import numpy as np
from numpy.typing import NDArray

from calibtool.geometry import PARAM_NAMES_6DOF
from calibtool.solver.calibration import TIME_OFFSET, calib_params
from calibtool.solver.graph import BIAS_KEY, GraphIndex
from calibtool.solver.observability import CalibParam, ObservabilityResult
from calibtool.solver.problem import CalibProblem
from calibtool.solver.results import (
    OdometrySolution,
    ResidualBlock,
    SensorSolution,
    TrajectoryEstimate,
    Verdict,
)

RESIDUAL_GROUPS_SKIPPED = ("calibration_prior", "first_pose")


def _param_slices(problem: CalibProblem, index: GraphIndex) -> tuple[dict[str, slice], slice]:
    """Where each sensor's block (6, or 7 with its clock offset) and the odometry block sit in the
    user-order calibration vector."""
    out, k = {}, 0
    for s in problem.sensors:
        n = 7 if s.name in index.time_offset_keys else 6
        out[s.name] = slice(k, k + n)
        k += n
    return out, slice(k, k + len(problem.odometry.param_names))


def sensor_estimates(
    problem: CalibProblem,
    values: gtsam.Values,
    index: GraphIndex,
    cov_user: NDArray[np.float64],
    verdicts: Sequence[Verdict],
) -> dict[str, SensorSolution]:
    """Per sensor name: the solved T_base_sensor, its xyz-rpy(-clock offset) covariance block, sigmas,
    verdicts and clock offset."""
    out = {}
    slices, _ = _param_slices(problem, index)
    reasons = {p.label: p.reason for p in calib_params(problem) if p.fixed}
    for s in problem.sensors:
        sl = slices[s.name]
        cov = cov_user[sl, sl]
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        names = PARAM_NAMES_6DOF + ((TIME_OFFSET,) if sl.stop - sl.start == 7 else ())
        key = index.time_offset_keys.get(s.name)
        tau = float(values.atVector(key)[0]) if key is not None else float(s.time_offset_init_s)
        out[s.name] = SensorSolution(
            T_base_sensor=values.atPose3(index.extrinsic_keys[s.name]).matrix(),
            covariance=cov,
            sigma=dict(zip(names, sig.tolist(), strict=True)),
            observability=dict(zip(names, verdicts[sl], strict=True)),
            time_offset_s=tau,
            not_estimated={n: reasons[f"{s.name}.{n}"] for n in names if f"{s.name}.{n}" in reasons},
        )
    return out


def odometry_estimate(
    problem: CalibProblem,
    values: gtsam.Values,
    index: GraphIndex,
    cov_user: NDArray[np.float64],
    verdicts: Sequence[Verdict],
) -> OdometrySolution:
    """The bias parameters, their covariance block, sigmas and verdicts."""
    odo = problem.odometry
    _, sl = _param_slices(problem, index)
    cov = cov_user[sl, sl]
    omega = np.asarray(values.atVector(BIAS_KEY), float)
    return OdometrySolution(
        model=odo.model,
        params=dict(zip(odo.param_names, omega.tolist(), strict=True)),
        covariance=cov,
        sigma=dict(zip(odo.param_names, np.sqrt(np.clip(np.diag(cov), 0.0, None)).tolist(), strict=True)),
        observability=dict(zip(odo.param_names, verdicts[sl], strict=True)),
    )


def trajectory_estimates(
    problem: CalibProblem, values: gtsam.Values, index: GraphIndex
) -> dict[str, TrajectoryEstimate]:
    """Per log: optimized base poses (M, 4, 4) and landmarks id -> (4,) in odom."""
    out = {}
    for t in problem.trajectories:
        poses = np.array([values.atPose3(int(k)).matrix() for k in index.pose_keys[t.name]])
        lms = {
            j: np.asarray(values.atOrientedPlane3(key).planeCoefficients(), float).reshape(4)
            for (log, j), key in index.landmark_keys.items()
            if log == t.name
        }
        out[t.name] = TrajectoryEstimate(t.name, np.asarray(t.stamps_ns, np.int64), poses, lms)
    return out


def residual_blocks(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, index: GraphIndex
) -> dict[str, ResidualBlock]:
    """Raw and whitened residuals with robust weights, per factor group."""
    out = {}
    for group, fids in index.groups.items():
        if group in RESIDUAL_GROUPS_SKIPPED:
            continue
        raw, white, weight = [], [], []
        for fi in fids:
            f = cast(gtsam.NoiseModelFactor, graph.at(fi))
            e = np.asarray(f.unwhitenedError(values), dtype=np.float64)
            nm = f.noiseModel()
            if isinstance(nm, gtsam.noiseModel.Robust):
                w = nm.unweightedWhiten(e)
                kernel = cast(Any, nm.robust())  # the stubs' mEstimator.Base lacks weight()
                weight.append(float(kernel.weight(float(np.linalg.norm(w)))))
            else:
                w = nm.whiten(e)
                weight.append(1.0)
            raw.append(e)
            white.append(w)
        rows = index.plane_rows.get(group, list(range(len(fids))))
        out[group] = ResidualBlock(
            np.array(raw), np.array(white), np.array(weight), np.asarray(rows, dtype=np.int64)
        )
    return out


def data_sigma_dict(params: list[CalibParam], obs: ObservabilityResult) -> dict[str, float]:
    """Data-only sigma keyed by parameter label."""
    return {p.label: float(s) for p, s in zip(params, obs.data_sigma, strict=True)}
