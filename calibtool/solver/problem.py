"""The batch calibration problem handed to the back end (numpy only, no gtsam).

Frames: ``odom`` (one per log, the wheel-odometry frame), ``base_link`` (the robot), one frame per
sensor. ``T_a_b`` maps coordinates in frame ``b`` into frame ``a``. Planes are ``[a, b, c, d]`` with
``a x + b y + c z + d = 0`` and a unit normal (``calibtool.model.PlaneObs``). Several logs share the
extrinsics (one ``T_base_sensor`` per sensor) and the odometry bias; poses and plane landmarks are
per log, keyed by the log's ``TrajectoryData.name``.

Odometry increments (one array per keyframe interval ``i-1 -> i``, sub-steps in time order):

- ``twist_scale``: (K, 3) ``[d_forward_m, d_lateral_m, d_theta_rad]``, the planar twist of each
  sub-step times its duration in the base frame (equivalently the SE(2) logarithm of the relative
  odometry pose between consecutive samples). Corrected:
  ``[s_lin*d_fwd, s_lin*d_lat, s_ang*d_theta + c*d_fwd]`` with the curvature bias ``c`` (rad/m: the
  heading drift per metre of unequal wheel radii).
- ``diff_drive``: (K, 2) ``[dphi_left_rad, dphi_right_rad]`` wheel angle increments. Corrected:
  forward ``(r_L dphi_L + r_R dphi_R) / 2``, heading ``(r_R dphi_R - r_L dphi_L) / track``.

Each corrected sub-step is the SE(2) exponential of its twist; sub-steps compose exactly and the
product is lifted to SE(3) (z = 0, roll = pitch = 0) (``docs/formats.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from calibtool.solver.settings import SolverConfig

OdometryModel = Literal["twist_scale", "diff_drive"]
TWIST_SCALE_PARAMS: tuple[str, ...] = ("linear_scale", "angular_scale", "curvature_radpm")
DIFF_DRIVE_PARAMS: tuple[str, ...] = ("left_wheel_radius_m", "right_wheel_radius_m", "track_width_m")
ODOMETRY_PARAMS: dict[str, tuple[str, ...]] = {
    "twist_scale": TWIST_SCALE_PARAMS,
    "diff_drive": DIFF_DRIVE_PARAMS,
}
SENSOR_TYPES: tuple[str, ...] = ("lidar", "rgbd", "laser2d")
TIME_SHIFT_STEP_S = 0.002
"""Grid step of :class:`TimeShiftTable` (s)."""


@dataclass(frozen=True, eq=False)
class SensorSpec:
    """One sensor whose extrinsic ``T_base_sensor`` (4, 4) is estimated.

    ``T_base_sensor_init`` is the starting value and, unless ``T_base_sensor_prior`` is given, the
    mean of the prior, whose isotropic
    sigmas are ``prior_sigma_translation_m`` (m) and ``prior_sigma_rotation_rad`` (rad).
    ``type`` is ``'lidar'`` or ``'rgbd'`` (selects the motion-factor noise and use).
    """

    name: str
    frame_id: str
    type: str
    T_base_sensor_init: NDArray[np.float64]
    prior_sigma_translation_m: float = 0.2
    prior_sigma_rotation_rad: float = 0.2
    T_base_sensor_prior: NDArray[np.float64] | None = None
    time_offset_init_s: float = 0.0
    """Start (= prior mean) of the sensor's clock offset: it saw the world at odometry time
    ``stamp + time_offset_s`` (docs/formats.md)."""
    time_offset_prior_sigma_s: float = 0.1
    time_offset_range_s: float = 0.25
    """The offset is searched in ``time_offset_init_s +- time_offset_range_s``."""
    estimate_time_offset: bool = True
    """False holds the offset at ``time_offset_init_s`` (reported 'not_estimated')."""
    held_pose_params: Mapping[str, str] = field(default_factory=dict)
    """Pose parameters (``x y z roll pitch yaw`` names) held at the prior mean, with the reason the
    data cannot determine them (a 2D laser's z, roll and pitch): a tight prior along the sensor's
    own axes holds them (the base's axes for a level sensor), and they are reported
    'not_estimated' with that reason instead of counting as decided by their prior."""

    @property
    def prior_mean(self) -> NDArray[np.float64]:
        """(4, 4) mean of the extrinsic prior: ``T_base_sensor_prior``, or the start when None.

        Give the user's guess (hand measurement, ``/tf_static``) here when the start comes from a
        data-driven initialization, so that the data are not counted twice.
        """
        return np.asarray(
            self.T_base_sensor_init if self.T_base_sensor_prior is None else self.T_base_sensor_prior
        )


@dataclass(frozen=True, eq=False)
class OdometrySpec:
    """The odometry bias model, its starting values (= prior means) and prior sigmas.

    ``initial_params`` / ``prior_sigmas`` are keyed by :data:`ODOMETRY_PARAMS` names: scales
    (dimensionless, 1 = perfect) for ``twist_scale``; metres for ``diff_drive``.
    """

    model: OdometryModel
    initial_params: Mapping[str, float]
    prior_sigmas: Mapping[str, float]
    track_width_m: float | None = None
    """``twist_scale`` only: nominal track width tying the forward drift while turning to the
    curvature bias (both come from unequal wheel radii, docs/formats.md); None leaves it out."""

    @property
    def param_names(self) -> tuple[str, ...]:
        """Parameter names in the order of the bias vector Omega."""
        return ODOMETRY_PARAMS[self.model]

    def initial_vector(self) -> NDArray[np.float64]:
        """(n,) initial (= prior mean) bias vector in :attr:`param_names` order."""
        return np.array([float(self.initial_params[n]) for n in self.param_names])

    def prior_sigma_vector(self) -> NDArray[np.float64]:
        """(n,) prior sigmas in :attr:`param_names` order."""
        return np.array([float(self.prior_sigmas[n]) for n in self.param_names])

    @staticmethod
    def twist_scale(
        prior_sigma_scale: float = 0.05,
        prior_sigma_curvature_radpm: float = 0.05,
        track_width_m: float | None = None,
    ) -> OdometrySpec:
        """Scales start at 1 (perfect odometry), the curvature bias at 0 rad/m."""
        init = {"linear_scale": 1.0, "angular_scale": 1.0, "curvature_radpm": 0.0}
        sig = {"linear_scale": prior_sigma_scale, "angular_scale": prior_sigma_scale}
        sig["curvature_radpm"] = prior_sigma_curvature_radpm
        return OdometrySpec("twist_scale", init, sig, track_width_m)

    @staticmethod
    def diff_drive(wheel_radius_m: float, track_width_m: float, prior_sigma_m: float = 0.01) -> OdometrySpec:
        """Both wheels start at the nominal radius, the track at the nominal width."""
        init = dict(zip(DIFF_DRIVE_PARAMS, (wheel_radius_m, wheel_radius_m, track_width_m), strict=True))
        return OdometrySpec("diff_drive", init, {n: prior_sigma_m for n in DIFF_DRIVE_PARAMS})


@dataclass(frozen=True, eq=False)
class TrajectoryData:
    """One log's keyframes and the raw odometry between them.

    stamps_ns: (M,) int64 keyframe times. T_odom_base_init: (M, 4, 4) initial base poses in odom.
    increments: M-1 arrays, entry ``i-1`` holds the sub-steps of interval ``i-1 -> i`` (see module doc).
    odom_sigmas: (M-1, 3) ``[forward_m, lateral_m, yaw_rad]`` sigma of each interval's planar motion,
        or None to derive them from ``SolverConfig.odometry_noise``.
    turn_rate_excess_radps: (M-1,) how far the odometry's turn rate went up and back down within each
        interval (its total variation beyond the net change, rad/s; see
        ``OdometryNoise.turn_transient_s``), or None: no transients.
    """

    name: str
    stamps_ns: NDArray[np.int64]
    T_odom_base_init: NDArray[np.float64]
    increments: tuple[NDArray[np.float64], ...]
    odom_sigmas: NDArray[np.float64] | None = None
    time_shifts: TimeShiftTable | None = None
    """Base motion just before and after each keyframe (sensor clock offsets); None: no offsets."""
    turn_rate_excess_radps: NDArray[np.float64] | None = None

    @property
    def n_poses(self) -> int:
        """Number of keyframes M."""
        return len(self.stamps_ns)


@dataclass(frozen=True, eq=False)
class TimeShiftTable:
    """The base's planar motion from each keyframe to nearby times, from wheel odometry.

    grid_s: (G,) evenly spaced increasing shifts tau in seconds (G >= 2), covering every sensor's
        offset range.
    motion: (M, G, 3) ``[dx_m, dy_m, dtheta_rad]`` of ``T_base(t_i)^-1 T_base(t_i + tau)`` in the
    base frame at keyframe i (clamped at the ends of the odometry). A sensor with clock offset
    tau sees the world from ``T_odom_base(t_i) * Delta_i(tau) * T_base_sensor``.
    """

    grid_s: NDArray[np.float64]
    motion: NDArray[np.float64]
    _start: float = field(init=False, repr=False)
    _step: float = field(init=False, repr=False)
    _last_cell: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g = np.asarray(self.grid_s, float)
        step = (g[-1] - g[0]) / (len(g) - 1) if len(g) >= 2 else 0.0
        if len(g) < 2 or step <= 0 or not np.allclose(np.diff(g), step, rtol=1e-9, atol=1e-12):
            raise ValueError("TimeShiftTable.grid_s must hold >= 2 evenly spaced increasing shifts")
        object.__setattr__(self, "_start", float(g[0]))
        object.__setattr__(self, "_step", float(step))
        object.__setattr__(self, "_last_cell", len(g) - 2)

    @staticmethod
    def from_poses(
        stamps_ns: NDArray[np.int64],
        T_odom_base: NDArray[np.float64],
        pose_at: Callable[[NDArray[np.int64]], NDArray[np.float64]],
        span_ns: tuple[int, int],
        lo_s: float,
        hi_s: float,
    ) -> TimeShiftTable:
        """The table over ``[lo_s, hi_s]`` on a :data:`TIME_SHIFT_STEP_S` grid for keyframes
        ``stamps_ns`` (M,) at poses ``T_odom_base`` (M, 4, 4), the base's poses at other times from
        ``pose_at`` (ns -> (K, 4, 4)), those times clamped to ``span_ns``."""
        n = max(int(np.ceil((hi_s - lo_s) / TIME_SHIFT_STEP_S)), 1)
        grid = np.linspace(lo_s, lo_s + n * TIME_SHIFT_STEP_S, n + 1)
        t = stamps_ns[:, None] + np.round(grid * 1e9).astype(np.int64)[None, :]
        Tq = pose_at(np.clip(t, span_ns[0], span_ns[1]).reshape(-1))
        Ti = np.repeat(np.asarray(T_odom_base, float), len(grid), axis=0)
        R_t = np.transpose(Ti[:, :3, :3], (0, 2, 1))  # inv(T_i) @ T_q, planar part
        R = R_t @ Tq[:, :3, :3]
        d = np.einsum("kab,kb->ka", R_t, Tq[:, :3, 3] - Ti[:, :3, 3])
        motion = np.stack([d[:, 0], d[:, 1], np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=1)
        return TimeShiftTable(grid, motion.reshape(len(stamps_ns), len(grid), 3))

    def at_many(self, rows: NDArray[np.intp], tau_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K, 3) ``(dx, dy, dtheta)`` of keyframes ``rows`` (K,) at shifts ``tau_s`` (K,), as
        :meth:`at` does one at a time."""
        u = (np.asarray(tau_s, float) - self._start) / self._step
        k = np.clip(np.floor(np.nan_to_num(u)).astype(np.intp), 0, self._last_cell)
        w = np.clip(u - k, 0.0, 1.0)[:, None]
        a, b = self.motion[rows, k], self.motion[rows, k + 1]
        return a + w * (b - a)

    def at(self, i: int, tau_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``(dx, dy, dtheta)`` of keyframe ``i`` at shift ``tau_s`` and its derivative per second
        (linear interpolation between grid nodes, held beyond the ends; the slope of the cell).

        Called for every time-shifted factor at every linearization: plain float arithmetic on
        the even grid, no numpy search or array arithmetic."""
        step = self._step
        u = (tau_s - self._start) / step
        k = min(max(int(u), 0), self._last_cell) if u == u else 0
        w = min(max(u - k, 0.0), 1.0)
        a0, a1, a2, b0, b1, b2 = self.motion[i, k : k + 2].ravel().tolist()
        d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
        return (a0 + w * d0, a1 + w * d1, a2 + w * d2), (d0 / step, d1 / step, d2 / step)


@dataclass(frozen=True, eq=False)
class SensorMotionObs:
    """The sensor's own relative motion ``T_si_sj`` (4, 4) between keyframes i and j of a log.

    Maps sensor coordinates at keyframe j into the sensor frame at keyframe i. Sigmas per axis
    (m, rad); None takes the default of the sensor's type from ``SolverConfig.motion``.
    """

    log: str
    sensor: str
    i: int
    j: int
    T_si_sj: NDArray[np.float64]
    sigma_translation_m: float | None = None
    sigma_rotation_rad: float | None = None


@dataclass(frozen=True, eq=False)
class PlaneMeasurement:
    """A plane fitted at keyframe ``pose_index`` of ``log`` by ``sensor``, in the SENSOR frame.

    coeffs: (4,) unit normal, ``d >= 0`` (normal towards the sensor). covariance: (4, 4) of coeffs
    (rank 3 is fine). ``landmark`` is the id of the associated landmark of that log.
    """

    log: str
    pose_index: int
    sensor: str
    landmark: int
    coeffs: NDArray[np.float64]
    covariance: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LandmarkInit:
    """Initial value of a plane landmark (4,) in its log's odom frame; ``is_floor`` gets the floor prior."""

    id: int
    coeffs_world: NDArray[np.float64]
    is_floor: bool = False


LandmarkKey = tuple[str, int]


@dataclass(frozen=True, eq=False)
class Association:
    """What the E-step returns: plane measurements with their landmarks and the landmarks' inits."""

    planes: tuple[PlaneMeasurement, ...]
    landmarks: Mapping[LandmarkKey, LandmarkInit]


@dataclass(frozen=True, eq=False)
class CalibProblem:
    """Everything the back end needs; see the module docstring for frames and conventions.

    floor_height_m: z of the floor plane in ``base_link`` (0 when base_link lies on the floor).
    noise_scale: see the field; groups as in ``GraphIndex.groups``.
    landmarks: keyed by ``(log name, landmark id)``.
    """

    sensors: tuple[SensorSpec, ...]
    odometry: OdometrySpec
    trajectories: tuple[TrajectoryData, ...]
    motions: tuple[SensorMotionObs, ...]
    planes: tuple[PlaneMeasurement, ...]
    landmarks: Mapping[LandmarkKey, LandmarkInit]
    floor_height_m: float = 0.0
    settings: SolverConfig = field(default_factory=SolverConfig)
    noise_scale: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    """Measurement group -> widening of each whitened component of its noise models (fitted from
    the residuals, ``NoiseFit``; absent: as built); ``SolveOutput.noise_scale`` has the same form."""

    def sensor(self, name: str) -> SensorSpec:
        """The sensor called ``name``."""
        return next(s for s in self.sensors if s.name == name)

    def trajectory(self, name: str) -> TrajectoryData:
        """The log called ``name``."""
        return next(t for t in self.trajectories if t.name == name)


def is_rigid(T: NDArray[np.float64], tol: float = 1e-6) -> bool:
    """True when T is a finite (4, 4) rigid transform."""
    T = np.asarray(T, float)
    return T.shape == (4, 4) and are_rigid(T[None], tol)


def are_rigid(Ts: NDArray[np.float64], tol: float = 1e-6) -> bool:
    """True when Ts is an (M, 4, 4) stack of finite rigid transforms (R^T R = I and det R = 1 within
    ``tol``, absolute plus 1e-5 relative as ``np.allclose``; bottom row [0, 0, 0, 1])."""
    T = np.asarray(Ts, float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:, :3, :3]
    eye, bottom = np.eye(3), np.array([0.0, 0.0, 0.0, 1.0])
    return bool(
        np.all(np.abs(np.einsum("mji,mjk->mik", R, R) - eye) <= tol + 1e-5 * eye)
        and np.all(np.abs(np.linalg.det(R) - 1.0) < tol)
        and np.all(np.abs(T[:, 3] - bottom) <= tol + 1e-5 * bottom)
    )


def is_plane(coeffs: NDArray[np.float64], tol: float = 1e-6) -> bool:
    """True when coeffs is a finite (4,) plane with a unit normal."""
    c = np.asarray(coeffs, float)
    return c.shape == (4,) and bool(np.all(np.isfinite(c))) and bool(abs(np.linalg.norm(c[:3]) - 1.0) < tol)


def finite_positive(x: float | None) -> bool:
    """True for a finite number > 0."""
    return x is not None and math.isfinite(x) and x > 0
