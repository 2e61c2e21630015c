"""What the back end returns (numpy only): solutions, covariances, verdicts, residuals, trace.

The records hold what the solve determined, keyed by the names of the problem's sensors; what the
problem already said about a sensor (frame, type, starting value) stays in ``problem.py``. The
user-facing records (``calibtool.result.SensorEstimate``, ``OdometryEstimate``) are built from both
by ``pipeline.solve``.

Covariances of extrinsics are (6, 6) in ``x y z roll pitch yaw`` order (metres in ``base_link``,
URDF angles in radians), converted from GTSAM's ``[rot, trans]`` tangent with the Jacobian of the
angles (``tangent.py``). The odometry covariance is in the model's parameter order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from calibtool.solver.problem import LandmarkKey

if TYPE_CHECKING:
    from calibtool.solver.belief import JointBelief

Verdict = Literal["observable", "weak", "unobservable", "not_estimated"]
Status = Literal["ok", "degenerate", "failed"]


@dataclass(frozen=True, eq=False)
class SensorSolution:
    """The solved extrinsic of one sensor: T_base_sensor (4, 4), covariance (6, 6) xyz-rpy, or
    (7, 7) with the clock offset last, per-parameter sigma (m / rad / s), verdicts keyed ``x y z
    roll pitch yaw`` (and ``time_offset_s``) and the clock offset (s); not_estimated: why each
    parameter with verdict 'not_estimated' was held."""

    T_base_sensor: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sigma: dict[str, float]
    observability: dict[str, Verdict]
    time_offset_s: float = 0.0
    not_estimated: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class OdometrySolution:
    """The solved odometry bias in ``model``: params, sigma and verdicts keyed by parameter name
    (the model's order), covariance (n, n) in that order."""

    model: str
    params: dict[str, float]
    covariance: NDArray[np.float64]
    sigma: dict[str, float]
    observability: dict[str, Verdict]


@dataclass(frozen=True, eq=False)
class TrajectoryEstimate:
    """One log: stamps_ns (M,), optimized T_odom_base (M, 4, 4), landmarks id -> (4,) plane in odom."""

    name: str
    stamps_ns: NDArray[np.int64]
    T_odom_base: NDArray[np.float64]
    landmarks: dict[int, NDArray[np.float64]]


@dataclass(frozen=True, eq=False)
class ResidualBlock:
    """Residuals of one factor group at the solution.

    raw: (N, d) unwhitened errors (units of the factor: rad / m). whitened: (N, d) in sigmas.
    weights: (N,) robust-kernel weights (1 = inlier). rows: (N,) which measurement each row is:
    the index into ``problem.planes`` for 'plane:<sensor>' groups, the order the factors were
    added otherwise (intervals / poses log after log, accepted motions in problem order).
    """

    raw: NDArray[np.float64]
    whitened: NDArray[np.float64]
    weights: NDArray[np.float64]
    rows: NDArray[np.int64]


@dataclass(frozen=True)
class ConvergenceStep:
    """One entry of the convergence trace.

    kind 'lm': a Levenberg-Marquardt iteration; 'em': the end of an EM round. cost is GTSAM's
    0.5 * sum of (robust) squared whitened errors; param_change the largest change of a
    calibration parameter over the step, in tolerances; association_changes for EM rounds.
    """

    iteration: int
    cost: float
    param_change: float
    kind: Literal["lm", "em"] = "lm"
    association_changes: int = 0


@dataclass(frozen=True, eq=False)
class SolveOutput:
    """Everything a solve produced.

    calib_param_names: ``'<sensor>.<x|y|z|roll|pitch|yaw>'`` then ``'odometry.<param>'``, the order
    of calib_covariance (posterior, user units) and data_information (information from the data
    alone, priors on extrinsics and bias removed, user units). data_sigma: sigma the data alone
    would give each parameter (inf where unobservable). unobservable_directions: words per
    unobservable direction, then per weak one (marked '(weak, k tolerances)').
    prior_dominated: labels of the parameters whose posterior sigma stayed above
    ``prior_dominance_ratio`` of their prior sigma (decided by their prior, not the data).
    """

    status: Status
    message: str
    sensors: dict[str, SensorSolution]
    odometry: OdometrySolution
    trajectories: dict[str, TrajectoryEstimate]
    residuals: dict[str, ResidualBlock]
    convergence: tuple[ConvergenceStep, ...]
    final_cost: float
    unobservable_directions: tuple[str, ...]
    calib_param_names: tuple[str, ...]
    calib_covariance: NDArray[np.float64]
    data_information: NDArray[np.float64]
    data_sigma: dict[str, float]
    diagnostics: dict[str, float] = field(default_factory=dict)
    prior_dominated: tuple[str, ...] = ()
    belief: JointBelief | None = None
    """The joint belief over calibration, last poses and landmarks (None when the solve failed)."""
    noise_scale: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """Measurement group -> per whitened component, how many times its noise model was widened from
    the residuals (``NoiseFit``); groups not widened are absent."""

    def landmark_coeffs(self) -> dict[LandmarkKey, NDArray[np.float64]]:
        """All landmarks keyed (log, id), planes (4,) in their log's odom frame."""
        return {(t.name, j): c for t in self.trajectories.values() for j, c in t.landmarks.items()}
