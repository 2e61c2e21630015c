"""The calibration block: its user-unit vector, tolerances, and marginal / data-only information.

User order: per sensor ``x y z roll pitch yaw`` (metres in base_link, URDF angles) and, when the
problem has time-shift tables, ``time_offset_s`` (seconds), then the odometry parameters. GTSAM's
tangent order per sensor is ``[rot, trans]`` (body axes); the
conversion uses :func:`calibtool.solver.tangent.xyzrpy_from_tangent_jacobian`.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import block_diag

from calibtool.geometry import PARAM_NAMES_6DOF, vec6_from_T, wrap_angle_rad
from calibtool.solver.graph import BIAS_KEY, GraphIndex, has_time_offsets
from calibtool.solver.observability import CalibParam
from calibtool.solver.problem import CalibProblem
from calibtool.solver.settings import Tolerances
from calibtool.solver.tangent import xyzrpy_from_tangent_jacobian

TIME_OFFSET = "time_offset_s"
TIME_OFFSET_HELD_REASON = "held by the config (time_offset.estimate: false)"


def calib_params(problem: CalibProblem) -> list[CalibParam]:
    """The calibration parameters in user order, with their tolerances and prior sigmas."""
    tol: Tolerances = problem.settings.observability.tolerances
    out: list[CalibParam] = []
    for s in problem.sensors:
        for k, name in enumerate(PARAM_NAMES_6DOF):
            is_t = k < 3
            reason = s.held_pose_params.get(name, "")
            out.append(
                CalibParam(
                    s.name,
                    name,
                    tol.of(s.name, name, problem.odometry.model),
                    s.prior_sigma_translation_m if is_t else s.prior_sigma_rotation_rad,
                    name in s.held_pose_params,
                    reason,
                )
            )
        if has_time_offsets(problem):
            fixed = not s.estimate_time_offset
            why = TIME_OFFSET_HELD_REASON if fixed else ""
            out.append(
                CalibParam(
                    s.name,
                    TIME_OFFSET,
                    tol.of(s.name, TIME_OFFSET, problem.odometry.model),
                    s.time_offset_prior_sigma_s,
                    fixed,
                    why,
                )
            )
    odo = problem.odometry
    for name, sig in zip(odo.param_names, odo.prior_sigma_vector(), strict=True):
        out.append(CalibParam("odometry", name, tol.of("odometry", name, odo.model), float(sig)))
    return out


def calib_vector(values: gtsam.Values, problem: CalibProblem, index: GraphIndex) -> NDArray[np.float64]:
    """(n,) user-order calibration vector of ``values``."""
    parts = []
    for s in problem.sensors:
        parts.append(vec6_from_T(values.atPose3(index.extrinsic_keys[s.name]).matrix()))
        if s.name in index.time_offset_keys:
            parts.append(np.asarray(values.atVector(index.time_offset_keys[s.name]), float))
    parts.append(np.asarray(values.atVector(BIAS_KEY), float))
    return np.concatenate(parts)


def normalized_change(a: NDArray[np.float64], b: NDArray[np.float64], params: list[CalibParam]) -> float:
    """Largest |b - a| over the calibration parameters, in tolerances (angles wrapped)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    is_angle = np.array([p.group != "odometry" and p.name in ("roll", "pitch", "yaw") for p in params])
    d[is_angle] = wrap_angle_rad(d[is_angle])
    tol = np.array([p.tolerance for p in params])
    return float(np.max(np.abs(d) / tol)) if len(d) else 0.0


def _calib_keys(problem: CalibProblem, index: GraphIndex) -> list[int]:
    keys = []
    for s in problem.sensors:
        keys.append(index.extrinsic_keys[s.name])
        if s.name in index.time_offset_keys:
            keys.append(index.time_offset_keys[s.name])
    return [*keys, BIAS_KEY]


def _to_user_jacobian(values: gtsam.Values, problem: CalibProblem, index: GraphIndex) -> NDArray[np.float64]:
    """Block-diagonal d(user vector) / d(tangent) at ``values``."""
    blocks = []
    for s in problem.sensors:
        blocks.append(xyzrpy_from_tangent_jacobian(values.atPose3(index.extrinsic_keys[s.name]).matrix()))
        if s.name in index.time_offset_keys:
            blocks.append(np.eye(1))
    blocks.append(np.eye(len(problem.odometry.param_names)))
    return block_diag(*blocks)


def _prior_information(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, keys: list[int], index: GraphIndex
) -> NDArray[np.float64]:
    """Tangent information the priors on E and B add, linearized at ``values``."""
    offsets = np.cumsum([0] + [_dim(values, k) for k in keys])
    info = np.zeros((offsets[-1], offsets[-1]))
    for fi in index.calib_priors:
        lin = graph.at(fi).linearize(values)
        A, _ = lin.jacobian()
        k = keys.index(lin.keys()[0])
        sl = slice(offsets[k], offsets[k + 1])
        info[sl, sl] += A.T @ A
    return info


def _dim(values: gtsam.Values, key: int) -> int:
    if key == BIAS_KEY or gtsam.Symbol(key).chr() == ord("t"):
        return len(values.atVector(key))
    return 6


def calibration_information(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, problem: CalibProblem, index: GraphIndex
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(posterior covariance, data-only information), both (n, n) in user units.

    The joint marginal of the calibration keys comes from GTSAM's sparse ``Marginals``; the
    data-only information is its inverse minus the priors' information at the solution (the
    priors act on these keys only, so this is the Schur complement of the data-only Hessian).
    """
    keys = _calib_keys(problem, index)
    joint = gtsam.Marginals(graph.linearize(values), values).jointMarginalCovariance(keys)
    dims = [_dim(values, k) for k in keys]
    off = np.cumsum([0, *dims])
    cov = np.zeros((off[-1], off[-1]))
    for a, ka in enumerate(keys):
        for b, kb in enumerate(keys):
            cov[off[a] : off[a + 1], off[b] : off[b + 1]] = joint.at(ka, kb)
    cov = 0.5 * (cov + cov.T)
    w, V = np.linalg.eigh(cov)
    info_post = (V / np.clip(w, np.finfo(float).tiny, None)) @ V.T
    info_data = info_post - _prior_information(graph, values, keys, index)
    J = _to_user_jacobian(values, problem, index)
    Jinv = np.linalg.inv(J)
    return J @ cov @ J.T, Jinv.T @ info_data @ Jinv
