"""The dense information matrix of a (small) problem's graph at its start values, for prediction.

``plan-next`` predicts a drive as a problem whose measurements equal their predictions (zero
residuals); the Gauss-Newton Hessian of its graph at the start values is then its information.
The calibration priors are left out (the planner adds the saved posterior instead), and so, for a
continuation of an earlier chunk, are the gauge prior on the first pose and the floor prior.
"""

from __future__ import annotations

from collections.abc import Mapping

import gtsam
import numpy as np
from numpy.typing import NDArray

from calibtool.solver.calibration import _calib_keys
from calibtool.solver.graph import StartValues, build_graph, without_factors
from calibtool.solver.odometry import OdometryIntegrator
from calibtool.solver.problem import CalibProblem


def information_matrix(
    problem: CalibProblem,
    start: StartValues,
    integrators: Mapping[str, OdometryIntegrator],
    *,
    continuation: bool = False,
) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    """(H, landmark ids) of a one-trajectory problem: H over the calibration tangent (per sensor
    ``E [, t]``, then the bias, as the solver orders it), then each used landmark (by id, 3 each),
    then every pose (6 each). A variable without a factor (a sensor that saw nothing) has zero
    rows and columns. ``continuation``: also leave out the first-pose and floor priors."""
    graph, values, index = build_graph(problem, start, integrators)
    drop = set(index.calib_priors)
    if continuation:
        drop |= set(index.groups.get("first_pose", [])) | set(index.groups.get("floor_prior", []))
    keep = without_factors(graph, np.array(sorted(drop), np.int64))
    (log,) = [t.name for t in problem.trajectories]
    lm_ids = tuple(sorted(j for (_, j) in index.landmark_keys))
    columns: dict[int, NDArray[np.intp]] = {}
    at = 0
    for key in _calib_keys(problem, index):
        dim = 6 if key in index.extrinsic_keys.values() else len(values.atVector(key))
        columns[key] = np.arange(at, at + dim)
        at += dim
    for j in lm_ids:
        columns[index.landmark_keys[(log, j)]] = np.arange(at, at + 3)
        at += 3
    for key in index.pose_keys[log]:
        columns[int(key)] = np.arange(at, at + 6)
        at += 6
    linear = keep.linearize(values)
    in_graph = linear.keys()
    present = [k for k in columns if in_graph.count(k)]
    order = gtsam.Ordering()
    for k in present:
        order.push_back(k)
    H_present, _ = linear.hessian(order)
    idx = np.concatenate([columns[k] for k in present])
    H = np.zeros((at, at))
    H[np.ix_(idx, idx)] = H_present
    return H, lm_ids
