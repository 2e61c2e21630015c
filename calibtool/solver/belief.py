"""The joint Gaussian belief a solve ends with, for planning the next drive (numpy out, gtsam in).

The joint marginal of the calibration keys (every sensor's extrinsic ``E(s)``, its clock offset
``t(s)`` when estimated, the odometry bias ``B(0)``), the last keyframe pose of each log and that
log's plane landmarks, in GTSAM's tangent coordinates at the solution: Pose3 ``[rot, trans]``
(right perturbation), OrientedPlane3 ``[normal tangent (2), distance]``, vectors as they are.
The priors on the calibration act on calibration keys only, so the data-only information of the
same keys is the posterior information minus the priors' (``prior_information``).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from calibtool.solver.calibration import _calib_keys, _prior_information, _to_user_jacobian
from calibtool.solver.graph import GraphIndex
from calibtool.solver.problem import CalibProblem, LandmarkKey


@dataclass(frozen=True, eq=False)
class JointBelief:
    """The belief over calibration, last poses and landmarks (see the module docstring).

    blocks: one ``(kind, name, dim)`` per variable in the order of the matrices: kind ``extrinsic``
    / ``time_offset`` (name = sensor), ``bias`` (name ``odometry``), ``last_pose`` (name = log),
    ``landmark`` (name ``<log>/<id>``). covariance / information: (N, N) joint, tangent units.
    prior_information: (C, C) the calibration priors' information over the first C (calibration)
    coordinates. user_from_tangent: (C, C) Jacobian of the user-unit calibration vector
    (``x y z roll pitch yaw [time_offset_s]`` per sensor, then the odometry parameters) w.r.t. the
    calibration tangent. last_pose_index: per log, the keyframe index of its last pose.
    """

    blocks: tuple[tuple[str, str, int], ...]
    covariance: NDArray[np.float64]
    information: NDArray[np.float64]
    prior_information: NDArray[np.float64]
    user_from_tangent: NDArray[np.float64]
    T_base_sensor: dict[str, NDArray[np.float64]]
    time_offset_s: dict[str, float]
    omega: NDArray[np.float64]
    T_odom_last: dict[str, NDArray[np.float64]]
    last_pose_index: dict[str, int]
    landmarks: dict[LandmarkKey, NDArray[np.float64]]

    @property
    def n_calib(self) -> int:
        """Number C of calibration tangent coordinates (the first C rows)."""
        return sum(d for k, _, d in self.blocks if k in ("extrinsic", "time_offset", "bias"))


def joint_belief(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, problem: CalibProblem, index: GraphIndex
) -> JointBelief:
    """The joint belief of ``graph`` linearized at ``values`` (GTSAM's sparse ``Marginals``)."""
    calib = _calib_keys(problem, index)
    blocks: list[tuple[str, str, int]] = []
    for s in problem.sensors:
        blocks.append(("extrinsic", s.name, 6))
        if s.name in index.time_offset_keys:
            blocks.append(("time_offset", s.name, 1))
    blocks.append(("bias", "odometry", len(problem.odometry.param_names)))
    keys = list(calib)
    last_index: dict[str, int] = {}
    for traj in problem.trajectories:
        pose_keys = index.pose_keys[traj.name]
        last_index[traj.name] = len(pose_keys) - 1
        keys.append(int(pose_keys[-1]))
        blocks.append(("last_pose", traj.name, 6))
        for (log, j), key in sorted(index.landmark_keys.items(), key=lambda kv: kv[0][1]):
            if log == traj.name:
                keys.append(key)
                blocks.append(("landmark", f"{log}/{j}", 3))
    joint = gtsam.Marginals(graph.linearize(values), values).jointMarginalCovariance(keys)
    dims = [d for _, _, d in blocks]
    off = np.cumsum([0, *dims])
    cov = np.zeros((off[-1], off[-1]))
    for a, ka in enumerate(keys):
        for b, kb in enumerate(keys[a:], start=a):
            block = joint.at(ka, kb)
            cov[off[a] : off[a + 1], off[b] : off[b + 1]] = block
            cov[off[b] : off[b + 1], off[a] : off[a + 1]] = block.T
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    info = (V / np.clip(w, np.finfo(float).tiny, None)) @ V.T
    return JointBelief(
        blocks=tuple(blocks),
        covariance=cov,
        information=0.5 * (info + info.T),
        prior_information=_prior_information(graph, values, calib, index),
        user_from_tangent=_to_user_jacobian(values, problem, index),
        T_base_sensor={
            s.name: values.atPose3(index.extrinsic_keys[s.name]).matrix() for s in problem.sensors
        },
        time_offset_s={
            s.name: float(values.atVector(k)[0])
            for s in problem.sensors
            if (k := index.time_offset_keys.get(s.name)) is not None
        },
        omega=np.asarray(values.atVector(calib[-1]), float),
        T_odom_last={
            t.name: values.atPose3(int(index.pose_keys[t.name][-1])).matrix() for t in problem.trajectories
        },
        last_pose_index=last_index,
        landmarks={
            k: np.asarray(values.atOrientedPlane3(key).planeCoefficients(), float)
            for k, key in index.landmark_keys.items()
        },
    )
