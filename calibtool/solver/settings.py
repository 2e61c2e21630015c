"""Settings of the batch SCLAM back end (pydantic, no gtsam import: ``config.py`` imports this).

Every field carries its unit in its name. Defaults come from the figures in ``DOMAIN_NOTES.md``
(KISS-ICP relative-motion errors, single-frame plane fits) and from the tolerances the project
reports against (5 mm, 0.1 degree, 0.5 % scale).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from calibtool.strict import Strict

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PositiveInt = Annotated[int, Field(gt=0)]


class OptimizerSettings(Strict):
    """Levenberg-Marquardt on the whole graph (sparse multifrontal Cholesky, COLAMD ordering)."""

    max_iterations: PositiveInt = Field(default=100, description="LM iterations per solve")
    relative_error_tol: PositiveFloat = Field(
        default=1e-5, description="stop when the cost decreases by less than this fraction"
    )
    absolute_error_tol: PositiveFloat = Field(
        default=1e-8, description="stop when the cost decreases by less than this (cost units)"
    )
    calibration_change_tol: PositiveFloat = Field(
        default=0.01,
        description="also stop when a step moves every calibration parameter by less than this many "
        "tolerances (robust reweighting makes the last steps shrink only geometrically)",
    )
    lambda_initial: PositiveFloat = Field(default=1e-5, description="initial LM damping")
    lambda_upper_bound: PositiveFloat = Field(default=1e7, description="LM gives up past this damping")


class RobustKernel(Strict):
    """M-estimator applied to sensor factors (planes, sensor motion).

    GTSAM reweights a factor by the Mahalanobis norm of its whole residual (block scheme), whose
    inlier spread grows with the factor's dimension; the width k is therefore the square root of
    the chi-square quantile ``width_quantile`` for that dimension (k = 2.80 for a 3-dim plane
    factor, 3.55 for a 6-dim motion factor at 0.95).
    """

    kind: Literal["huber", "cauchy", "none"] = Field(
        default="cauchy",
        description="cauchy: a gross outlier (a plane fitted across two surfaces, a wrong association) "
        "loses its pull; with huber it keeps a constant one, which held RGB-D-only lever arms 4-7 mm "
        "off, outside 3 sigma, on the simulated figure-eight",
    )
    width_quantile: Annotated[float, Field(gt=0, lt=1)] = Field(
        default=0.95, description="chi-square quantile of an inlier's squared whitened norm"
    )


class MotionNoise(Strict):
    """Noise of a sensor's own relative-motion measurement (KISS-ICP between keyframes).

    The defaults per sensor type are the per-axis sigmas matching the medians measured over 1 s
    windows (a 3D Gaussian's norm has median 1.54 sigma): LiDAR 2.8 cm / 0.6 degree median,
    RGB-D 26-36 cm / 1.7-2.8 degree median (unusable: off by default).
    """

    use: bool = Field(default=True, description="add this sensor type's motion factors at all")
    sigma_translation_m: PositiveFloat = 0.018
    sigma_rotation_rad: PositiveFloat = Field(default=math.radians(0.4))
    gate_translation_m: PositiveFloat = Field(
        default=0.15, description="drop a motion whose |translation| differs from odometry's by more"
    )
    gate_rotation_rad: PositiveFloat = Field(
        default=math.radians(3.0), description="drop a motion whose rotation angle differs by more"
    )


def _rgbd_motion_default() -> MotionNoise:
    return MotionNoise(use=False, sigma_translation_m=0.2, sigma_rotation_rad=math.radians(1.5))


def _laser2d_motion_default() -> MotionNoise:
    """A 2D scan's ICP odometry: as good as a LiDAR's in a room with walls in range (planar only:
    the out-of-plane parts of its motion are zero by construction, as the base's are)."""
    return MotionNoise(sigma_translation_m=0.018, sigma_rotation_rad=math.radians(0.4))


class MotionFactors(Strict):
    """Sensor motion factor noise per sensor type."""

    lidar: MotionNoise = MotionNoise()
    rgbd: MotionNoise = Field(default_factory=_rgbd_motion_default)
    laser2d: MotionNoise = Field(default_factory=_laser2d_motion_default)


class OdometryNoise(Strict):
    """Noise of the wheel-odometry motion between consecutive keyframes, when the problem gives none.

    Planar sigmas grow with the interval's motion: sigma = floor + fraction * |motion|; the sideways
    sigma adds half the heading sigma times the distance (a heading error within the interval) to
    its own small slip term. The sideways sigma is what ties each sensor's yaw to the direction the
    wheels drive. The out-of-plane components (z, roll, pitch of the relative motion) model floor
    unevenness.
    """

    translation_fraction: PositiveFloat = Field(default=0.01, description="forward sigma per metre travelled")
    translation_floor_m: PositiveFloat = Field(
        default=0.0005,
        description="per interval; keyframes of several sensors make short intervals, so a large floor "
        "(2 mm) would swamp the distance-proportional term and hide the wheel scale",
    )
    lateral_fraction: PositiveFloat = Field(
        default=0.002,
        description="sideways sigma per metre travelled, beyond what the heading error explains: a "
        "differential drive does not move sideways (nonholonomic), so slip is all that adds",
    )
    lateral_floor_m: PositiveFloat = 0.0005
    rotation_fraction: PositiveFloat = Field(default=0.01, description="sigma per radian turned")
    rotation_per_metre_rad: PositiveFloat = Field(default=0.002, description="heading sigma per metre")
    rotation_floor_rad: PositiveFloat = Field(default=math.radians(0.02), description="per interval")
    turn_transient_s: NonNegativeFloat = Field(
        default=0.015,
        description="heading sigma per rad/s that the reported turn rate rose and fell again within an "
        "interval: a drive does not follow short turn commands the way its encoders or its command-fed "
        "odometry report them (a 0.05 s pulse of 1.6 rad/s turned a real robot 0.02-0.05 rad less than "
        "its odometry said); 0 turns the term off",
    )
    turn_rate_step_s: PositiveFloat = Field(
        default=0.1, description="the time step of the turn rate that turn_transient_s looks at"
    )
    turn_accel_allowance_radps2: NonNegativeFloat = Field(
        default=0.0,
        description="changes of the turn rate up to this angular acceleration count as the drive "
        "following its command, not as transients; 0: every rise and fall counts (a smooth spin's peak "
        "too, which on the simulated samples stays below frontend.keyframes.max_turn_rate_excess_radps)",
    )
    out_of_plane_sigma_m: PositiveFloat = Field(default=0.005, description="z of each relative motion")
    out_of_plane_sigma_rad: PositiveFloat = Field(
        default=math.radians(0.3), description="roll / pitch of each relative motion"
    )
    robust: bool = Field(
        default=True,
        description="the sensor factors' robust kernel on every odometry interval too: a wheel slipping "
        "on the floor for half a second otherwise pulls both scales by about a percent",
    )


class FlatFloorPrior(Strict):
    """Per-keyframe prior that ``base_link`` stays on a flat floor (z, roll, pitch in ``odom``)."""

    use: bool = True
    sigma_z_m: PositiveFloat = 0.005
    sigma_roll_rad: PositiveFloat = Field(default=math.radians(0.3))
    sigma_pitch_rad: PositiveFloat = Field(default=math.radians(0.3))


class FloorLandmarkPrior(Strict):
    """Prior tying each log's floor landmark to the plane ``z = floor height`` with normal +z."""

    use: bool = True
    sigma_normal_rad: PositiveFloat = Field(default=math.radians(0.05))
    sigma_distance_m: PositiveFloat = 0.001


class FirstPosePrior(Strict):
    """Gauge prior fixing each log's first base pose at its initial value (odom frame)."""

    sigma_translation_m: PositiveFloat = 1e-4
    sigma_rotation_rad: PositiveFloat = 1e-4


class PlaneNoise(Strict):
    """Noise floor added (in quadrature) to each plane measurement's own covariance."""

    floor_normal_rad: PositiveFloat = Field(default=math.radians(0.03))
    floor_distance_m: PositiveFloat = 0.001


class EMSettings(Strict):
    """Expectation-maximization: re-associate planes (E-step), optimize (M-step), repeat."""

    max_iterations: PositiveInt = 10
    max_association_changes: Annotated[int, Field(ge=0)] = Field(
        default=0, description="converged when at most this many observations changed landmark"
    )
    param_change_tol: PositiveFloat = Field(
        default=0.1, description="converged when every calibration change is below this many tolerances"
    )


class Tolerances(Strict):
    """What 'good enough' means per calibration parameter (normalizes information and reports)."""

    translation_m: PositiveFloat = 0.005
    rotation_rad: PositiveFloat = Field(default=math.radians(0.1))
    odometry_scale: PositiveFloat = Field(
        default=0.005,
        description="linear / angular scale (1 = 100 %): 0.5 %, the same as 0.5 mm on a 10 cm wheel "
        "(odometry_geometry_m), and below the per-metre noise of wheel odometry",
    )
    odometry_curvature_radpm: PositiveFloat = Field(
        default=0.003, description="curvature bias, rad of heading per metre driven (0.17 deg/m)"
    )
    odometry_geometry_m: PositiveFloat = Field(default=0.0005, description="wheel radii and track width")
    time_offset_s: PositiveFloat = Field(
        default=0.002, description="sensor clock offset against the odometry"
    )

    @staticmethod
    def key_of(owner: str, name: str, odometry_model: str) -> str:
        """The field holding the tolerance of parameter ``owner.name`` (``owner`` a sensor name or
        ``odometry``; ``name`` one of ``x y z roll pitch yaw time_offset_s`` or an odometry
        parameter of ``odometry_model``)."""
        if owner != "odometry":
            if name == "time_offset_s":
                return "time_offset_s"
            return "translation_m" if name in ("x", "y", "z") else "rotation_rad"
        if name == "curvature_radpm":
            return "odometry_curvature_radpm"
        return "odometry_scale" if odometry_model == "twist_scale" else "odometry_geometry_m"

    def of(self, owner: str, name: str, odometry_model: str) -> float:
        """The tolerance of parameter ``owner.name`` (:meth:`key_of`)."""
        return float(getattr(self, self.key_of(owner, name, odometry_model)))


class ObservabilitySettings(Strict):
    """Turns the data-only information of the calibration block into verdicts.

    Information is normalized by the tolerances: a direction with normalized information 1 is
    determined by the data alone to one tolerance. ``rank_tolerance`` is Maye's column-normalized
    rank test (singular value > s_max * n * rank_tolerance).
    """

    tolerances: Tolerances = Tolerances()
    rank_tolerance: PositiveFloat = 1e-3
    weak_sigma_ratio: PositiveFloat = Field(
        default=1.0, description="data-only sigma above this many tolerances: 'weak'"
    )
    unobservable_sigma_ratio: PositiveFloat = Field(
        default=100.0, description="data-only sigma above this many tolerances: 'unobservable'"
    )
    participation: PositiveFloat = Field(
        default=0.05,
        description="a parameter takes part in a direction when |component| >= this * the largest one "
        "(tolerance units): moving the leading parameter by 100 tolerances moves it by 5",
    )
    prior_dominance_ratio: PositiveFloat = Field(
        default=0.5, description="posterior sigma above this fraction of the prior sigma: decided by prior"
    )

    @model_validator(mode="after")
    def _ordered(self) -> ObservabilitySettings:
        if self.unobservable_sigma_ratio <= self.weak_sigma_ratio:
            raise ValueError("unobservable_sigma_ratio must exceed weak_sigma_ratio")
        return self


class NoiseFit(Strict):
    """Noise models widened from the residuals (a posteriori scale, robust to outliers).

    After an optimization, each measurement group ('odometry', 'motion:<sensor>', 'plane:<sensor>')
    with at least ``min_factors`` factors gets a scale per whitened component: the sigma of the bulk
    of that component over the group (from the median absolute value, refined by the RMS within
    three sigmas, so the outliers the robust kernel discounts do not widen it). A component whose
    scale exceeds ``refit_above`` is widened by it (the square-root information's row divided) and
    the problem is optimized again, at most ``max_rounds`` times. Scales below 1 are not applied: a
    model wider than the residuals stays (residuals miss the errors the free variables absorb, so a
    narrower one would be optimistic).
    """

    use: bool = Field(default=True, description="widen noise models whose residuals are wider than they say")
    min_factors: Annotated[int, Field(ge=2)] = Field(
        default=20, description="groups with fewer factors keep their noise models"
    )
    refit_above: Annotated[float, Field(gt=1.0)] = Field(
        default=1.2, description="optimize again when a group's residual scale exceeds this"
    )
    max_scale: Annotated[float, Field(gt=1.0)] = Field(
        default=20.0, description="largest total widening of a group's sigmas"
    )
    max_rounds: Annotated[int, Field(ge=1)] = 3


class SolverConfig(Strict):
    """Root of the back-end settings."""

    optimizer: OptimizerSettings = OptimizerSettings()
    robust: RobustKernel = RobustKernel()
    motion: MotionFactors = MotionFactors()
    odometry_noise: OdometryNoise = OdometryNoise()
    flat_floor: FlatFloorPrior = FlatFloorPrior()
    floor_landmark: FloorLandmarkPrior = FloorLandmarkPrior()
    first_pose: FirstPosePrior = FirstPosePrior()
    plane_noise: PlaneNoise = PlaneNoise()
    em: EMSettings = EMSettings()
    noise_fit: NoiseFit = NoiseFit()
    observability: ObservabilitySettings = ObservabilitySettings()
