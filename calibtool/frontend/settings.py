"""Settings of the front end: pydantic models, ``extra="forbid"``, unit-bearing names.

Defaults come from the measurements summarized in ``DOMAIN_NOTES.md`` (indoor room, 16-beam LiDAR at
10 Hz, RGB-D clouds of a few thousand points at 6 Hz, robot speeds below 1 m/s). This module imports
only pydantic, so ``calibtool.config`` can nest :class:`FrontendConfig` at no import cost.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from calibtool.strict import Strict

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PositiveInt = Annotated[int, Field(gt=0)]


SensorTypeKey = Literal["lidar", "rgbd", "laser2d"]


def sensor_type_key(sensor_type: str) -> SensorTypeKey:
    """``"lidar"``, ``"rgbd"`` or ``"laser2d"`` from a string or a :class:`calibtool.model.SensorType`."""
    key = str(getattr(sensor_type, "value", sensor_type)).lower()
    if key == "lidar":
        return "lidar"
    if key == "rgbd":
        return "rgbd"
    if key == "laser2d":
        return "laser2d"
    raise ValueError(f"sensor type must be 'lidar', 'rgbd' or 'laser2d', got {sensor_type!r}")


class KissSettings(Strict):
    """KISS-ICP settings for one sensor type (unpacked into ``kiss_icp``'s config at the adapter)."""

    voxel_size_m: PositiveFloat = Field(
        default=0.25, description="map voxel size; frames are sampled at 0.5x and 1.5x"
    )
    max_range_m: PositiveFloat = Field(default=30.0, description="farther points are dropped")
    min_range_m: NonNegativeFloat = Field(default=0.3, description="closer points (robot body) are dropped")
    initial_threshold_m: PositiveFloat = Field(
        default=1.0, description="ICP correspondence threshold before adaptation"
    )
    min_motion_th_m: PositiveFloat = Field(
        default=0.05, description="motion after which the threshold starts adapting"
    )
    fixed_threshold_m: PositiveFloat | None = Field(default=None, description="None = adaptive threshold")
    deskew: bool = Field(
        default=True, description="constant-velocity deskew from per-point time, when clouds have it"
    )
    max_points_per_voxel: PositiveInt = Field(
        default=5,
        description="map points kept per voxel; 5 instead of kiss-icp's 20 cut the under-estimated "
        "travel of a 16-beam LiDAR in a synthetic room from 4.3 % to 1.5 %",
    )
    max_num_iterations: PositiveInt = 500
    convergence_criterion: PositiveFloat = 1e-4
    max_num_threads: Annotated[int, Field(ge=0, description="0 = all cores")] = 0
    min_points_per_frame: PositiveInt = Field(default=100, description="sparser frames are skipped")
    seed_with_wheel_odometry: bool = Field(
        default=True, description="predict each frame's motion from wheel odometry when a predictor is given"
    )

    @model_validator(mode="after")
    def _range_order(self) -> KissSettings:
        if self.min_range_m >= self.max_range_m:
            raise ValueError(
                f"min_range_m ({self.min_range_m}) must be below max_range_m ({self.max_range_m})"
            )
        return self


def _rgbd_kiss() -> KissSettings:
    return KissSettings(
        voxel_size_m=0.08,
        max_points_per_voxel=20,
        max_range_m=5.0,
        min_range_m=0.2,
        initial_threshold_m=0.5,
        min_motion_th_m=0.05,
        deskew=False,
    )


def _laser2d_kiss() -> KissSettings:
    """A 2D scan (z = 0 in its frame) has a few hundred to a thousand points: a fine voxel keeps the
    walls' lines dense enough for point-to-point ICP; kiss-icp registers the planar points as 3D
    ones, and a planar scan against a planar map keeps z, roll and pitch at zero."""
    return KissSettings(
        voxel_size_m=0.05,
        max_points_per_voxel=20,
        max_range_m=30.0,
        min_range_m=0.1,
        initial_threshold_m=0.5,
        min_motion_th_m=0.05,
        min_points_per_frame=50,
        deskew=True,
    )


class KissByType(Strict):
    """KISS-ICP settings per sensor type."""

    lidar: KissSettings = Field(default_factory=KissSettings)
    rgbd: KissSettings = Field(default_factory=_rgbd_kiss)
    laser2d: KissSettings = Field(default_factory=_laser2d_kiss)

    def for_type(self, sensor_type: str) -> KissSettings:
        """Settings of ``sensor_type`` (``"lidar"``, ``"rgbd"`` or ``"laser2d"``)."""
        key: KissSettings = getattr(self, sensor_type_key(sensor_type))
        return key


class KeyframeSettings(Strict):
    """A cloud becomes a keyframe when the base moved enough since the last one, or time passed."""

    min_translation_m: PositiveFloat = 0.15
    min_rotation_rad: PositiveFloat = Field(default=0.3, description="about 17 degrees")
    max_interval_s: PositiveFloat = Field(default=2.0, description="keyframe at least this often")
    max_turn_rate_excess_radps: PositiveFloat = Field(
        default=0.5,
        description="no keyframe where the wheel odometry's turn rate rises and falls again by more than "
        "this within the sensor's clock-offset range of the cloud (a short turn command): the base's "
        "motion there, which the clock offset is read against, is not what the wheels report",
    )


class PlaneSettings(Strict):
    """Plane extraction from one cloud: voxel downsampling, repeated RANSAC, least-squares refit."""

    voxel_size_m: PositiveFloat = 0.05
    distance_threshold_m: PositiveFloat = Field(default=0.03, description="RANSAC and refit inlier band")
    max_planes: PositiveInt = Field(default=6, description="planes kept per cloud")
    min_inliers: PositiveInt = Field(default=150, description="after voxel downsampling")
    ransac_iterations: PositiveInt = 200
    min_extent_m: PositiveFloat = Field(
        default=0.3, description="minimum 2-sigma half width along the plane's narrower in-plane axis"
    )
    min_incidence_rad: NonNegativeFloat = Field(
        default=0.08,
        description="median angle between the inliers' rays and the plane; lower = grazing, e.g. one "
        "near-horizontal LiDAR ring across all walls, which fits a false plane through the sensor",
    )
    refit_iterations: PositiveInt = Field(default=8, description="inlier re-selection rounds after RANSAC")
    band_sigmas: NonNegativeFloat = Field(
        default=3.0,
        description="after the first refit the inlier band is this many robust sigmas of the plane's own "
        "residuals, within [min_band_m, max_band_m] (0: distance_threshold_m throughout)",
    )
    min_band_m: PositiveFloat = Field(default=0.01, description="narrowest inlier band of a refit")
    max_band_m: PositiveFloat = Field(default=0.08, description="widest inlier band of a refit")
    range_weighted: bool = Field(
        default=True,
        description="fit each plane by least squares in range (noise along the rays) instead of "
        "orthogonal distance, which the rays' noise tilts towards them",
    )
    seed: int = Field(default=0, description="seed of the RANSAC sampler")

    @model_validator(mode="after")
    def _band_order(self) -> PlaneSettings:
        if self.min_band_m > self.max_band_m:
            raise ValueError(f"min_band_m ({self.min_band_m}) must not exceed max_band_m ({self.max_band_m})")
        return self


def _rgbd_planes() -> PlaneSettings:
    return PlaneSettings(voxel_size_m=0.04, distance_threshold_m=0.04, min_inliers=100, min_extent_m=0.2)


class LineSettings(Strict):
    """Line extraction from one 2D scan (``calibtool.frontend.lines``): repeated RANSAC on the scan
    points, least-squares refit, split at gaps. Each line is the trace of a vertical plane."""

    distance_threshold_m: PositiveFloat = Field(default=0.05, description="RANSAC and refit inlier band")
    max_lines: PositiveInt = Field(default=8, description="lines kept per scan")
    min_inliers: PositiveInt = Field(default=20, description="points of a kept line (one run, no gap)")
    min_length_m: PositiveFloat = Field(
        default=0.5, description="minimum 2-sigma half length along the line (shorter: furniture legs)"
    )
    max_gap_m: PositiveFloat = Field(
        default=0.3, description="a line's inliers are split where consecutive ones lie farther apart"
    )
    min_incidence_rad: NonNegativeFloat = Field(
        default=0.15, description="median angle between the beams and the line; lower = grazing"
    )
    ransac_iterations: PositiveInt = 200
    refit_iterations: PositiveInt = Field(default=3, description="inlier re-selection rounds after RANSAC")
    tilt_sigma_rad: PositiveFloat = Field(
        default=0.5,
        description="sigma of the plane's tilt about the line: a horizontal scan does not measure it "
        "(a wide sigma lets 3D sensors' planes decide the tilt of a shared landmark)",
    )
    seed: int = Field(default=0, description="seed of the RANSAC sampler")


class PlanesByType(Strict):
    """Plane extraction settings per sensor type (RGB-D range noise grows with range squared);
    ``laser2d``: vertical planes from the lines of a 2D scan."""

    lidar: PlaneSettings = Field(default_factory=PlaneSettings)
    rgbd: PlaneSettings = Field(default_factory=_rgbd_planes)
    laser2d: LineSettings = Field(default_factory=LineSettings)

    def for_type(self, sensor_type: str) -> PlaneSettings:
        """Plane settings of ``sensor_type`` (``"lidar"`` or ``"rgbd"``; ``laser2d`` sensors extract
        lines with ``laser2d``, :class:`LineSettings`)."""
        key = sensor_type_key(sensor_type)
        if key == "laser2d":
            raise ValueError("laser2d sensors extract lines: use frontend.planes.laser2d (LineSettings)")
        return self.lidar if key == "lidar" else self.rgbd


class FloorSettings(Strict):
    """How the floor is recognized. The world (odometry) frame has the base moving in its z = 0 plane."""

    z_base_m: float | None = Field(
        default=None,
        description="floor height in the base frame (-0.12 for a base_link 0.12 m above the floor); "
        "None: from the log's TF tree (base_footprint -> base_link, or the odometry's child frame), "
        "else 0 (base_link assumed on the floor, and said so in the result)",
    )
    angle_gate_rad: PositiveFloat = Field(
        default=0.35, description="floor normal within this of +z (allows a 10 degree wrong nominal)"
    )
    height_gate_m: PositiveFloat = Field(default=0.3, description="floor within this of z_base_m")

    @property
    def z_m(self) -> float:
        """The floor height in the base frame, 0 where not resolved (``z_base_m`` None)."""
        return 0.0 if self.z_base_m is None else float(self.z_base_m)


class AssociationSettings(Strict):
    """Gates for grouping plane observations into landmarks (world frame)."""

    angle_gate_rad: PositiveFloat = Field(default=0.1, description="normals within this angle")
    distance_gate_m: PositiveFloat = Field(default=0.15, description="centroid to landmark plane distance")
    overlap_margin_m: NonNegativeFloat = Field(
        default=1.0, description="in-plane centroid distance allowed beyond the sum of the two extents"
    )
    mahalanobis_gate: PositiveFloat = Field(default=11.34, description="chi2(3) 99 %")
    pose_sigma_rot_rad: PositiveFloat = Field(
        default=0.02, description="uncertainty of T_world_sensor added to the gate's covariance"
    )
    pose_sigma_trans_m: PositiveFloat = 0.03
    extrinsic_sigma_rot_rad: NonNegativeFloat = Field(
        default=0.05,
        description="rotation error of each sensor's extrinsic, allowed for when an observation is "
        "matched to a landmark only other sensors saw so far (the first association runs on the "
        "guesses: two guesses 3 degrees off in opposite directions put one wall 6 degrees apart)",
    )
    match_to: Literal["recent", "fused"] = Field(
        default="recent",
        description="compare with a landmark's latest observation (robust to odometry drift) "
        "or with its fused plane",
    )
    min_observations: PositiveInt = Field(default=2, description="landmarks seen fewer times are dropped")


class HandEyeSettings(Strict):
    """Planar-aware extrinsic initialization from sensor and wheel-odometry relative motions."""

    pair_baseline_s: PositiveFloat = Field(default=1.5, description="time between the two poses of a pair")
    pair_stride_s: PositiveFloat = Field(default=0.25, description="time between successive pair starts")
    min_turn_rad: PositiveFloat = Field(default=0.1, description="pairs turning less do not inform the axis")
    max_pair_rotation_rad: PositiveFloat = Field(default=2.5, description="larger turns are ambiguous")
    max_rotation_disagreement_rad: PositiveFloat = Field(
        default=0.05, description="|angle(B) - angle(A)| above this marks a failed sensor motion"
    )
    ransac_iterations: PositiveInt = 300
    ransac_threshold_m: PositiveFloat = Field(default=0.08, description="planar translation residual")
    min_inlier_fraction: Annotated[float, Field(gt=0, le=1)] = Field(
        default=0.3, description="fewer coupling inliers than this: x, y, yaw left at the nominal"
    )
    seed: int = 0
    noise_floor_m: PositiveFloat = Field(default=0.005, description="lower bound of the residual sigma")
    noise_floor_rad: PositiveFloat = Field(
        default=0.002, description="lower bound of the axis residual sigma"
    )
    prior_sigma_m: PositiveFloat = Field(default=1.0, description="weak pull towards the nominal, metres")
    prior_sigma_rad: PositiveFloat = Field(default=1.0, description="weak pull towards the nominal, radians")
    observable_sigma_m: PositiveFloat = 0.02
    observable_sigma_rad: PositiveFloat = 0.01
    weak_sigma_m: PositiveFloat = 0.2
    weak_sigma_rad: PositiveFloat = 0.1


class MotionFactorSettings(Strict):
    """Which sensor relative motions are trusted as motion factors (gated against wheel odometry)."""

    baseline_s: PositiveFloat = Field(default=1.0, description="time between the two poses of a factor")
    max_translation_disagreement_m: PositiveFloat = Field(
        default=0.05,
        description="vs wheel odometry through the initialized extrinsic; LiDAR odometry that partly "
        "stalls along a corridor passed a 0.15 m gate and biased the lever arms by 8 mm",
    )
    max_rotation_disagreement_rad: PositiveFloat = Field(default=0.035, description="about 2 degrees")


class ReseedSettings(Strict):
    """When the front end runs again with the solved extrinsic as its guess.

    The guess shapes the front end: the wheel-odometry prediction that seeds kiss-icp (and with
    which it deskews a sweep) goes through it, as do the deskew fallback and the floor gate. From
    a guess 20 cm / 10 deg off, the seeded LiDAR sweeps of the figure-eight sample left the solved
    roll 0.066 deg off at a sigma of 0.018 deg (3.6 sigma). A sensor whose solution lies farther
    than this from the guess it was measured with is measured again from the solution, once.
    """

    translation_m: PositiveFloat = 0.1
    rotation_rad: PositiveFloat = Field(default=0.087, description="about 5 degrees")
    turning_sweep_rad: PositiveFloat = Field(
        default=0.026,
        description="about 1.5 degrees: a LiDAR whose keyframe sweeps the wheel odometry deskewed through "
        "the guess (its own odometry disagreeing) turned more than this over a sweep on average (counting "
        "the other keyframes as 0) is measured again from a solution farther than turning_translation_m / "
        "turning_rotation_rad from the guess: the turn carries the guess's tilt and lever arm into the "
        "planes. A 4 Hz LiDAR in a sparse hall driving a figure-eight of 0.6 m radius (9.2 degrees on "
        "average) came out 0.6 degree off in yaw at 8 sigma from a guess 41 mm / 2.7 degrees off; the "
        "figure-eight and corridor samples (0.7 and 0.6 degree) are not measured again",
    )
    turning_translation_m: PositiveFloat = 0.005
    turning_rotation_rad: PositiveFloat = Field(default=0.0017, description="about 0.1 degree")
    time_offset_s: PositiveFloat = Field(
        default=0.002,
        description="a clock offset solved farther than this (and than 2 sigma) from the one the clouds "
        "were measured with re-runs the front end on the odometry's clock (deskewing, keyframes, sensor "
        "odometry): each run leaves about a fifth of the offset it was measured with (docs/observability.md)",
    )
    max_time_offset_rounds: Annotated[int, Field(ge=0, le=5)] = Field(
        default=2, description="at most this many re-runs for clock offsets"
    )
    weak_time_offset_tolerances: NonNegativeFloat = Field(
        default=1.5,
        description="a clock offset the data determine only weakly is measured again too when its sigma "
        "is within this many tolerances (a front end measured far from the offset widens it a little); "
        "one known to tens of milliseconds is not (measured again there, a real log's fell into another "
        "solution)",
    )
    keyframe_density: Annotated[float, Field(ge=1.0, le=4.0)] = Field(
        default=1.5,
        description="a front end run again takes keyframes this many times more densely (divides "
        "frontend.keyframes.min_translation_m and min_rotation_rad): the clock offsets are read from the "
        "base's motion around each keyframe. On eight figure-eights with offsets of up to 80 ms, 1.5 left "
        "the offsets within 1.4 ms (3.6 ms with 1), for a quarter more time on logs measured again; a log "
        "that is not measured again (no offset, a close guess) is not slowed",
    )
    deskew_with_wheels: bool = Field(
        default=True,
        description="a LiDAR measured again deskews its sweeps with the wheel odometry through the solved "
        "extrinsic (on the odometry's clock) instead of its own odometry",
    )


class FrontendConfig(Strict):
    """Root of the front-end settings."""

    kiss: KissByType = Field(default_factory=KissByType)
    keyframes: KeyframeSettings = Field(default_factory=KeyframeSettings)
    reseed: ReseedSettings = Field(default_factory=ReseedSettings)
    planes: PlanesByType = Field(default_factory=PlanesByType)
    floor: FloorSettings = Field(default_factory=FloorSettings)
    association: AssociationSettings = Field(default_factory=AssociationSettings)
    handeye: HandEyeSettings = Field(default_factory=HandEyeSettings)
    motion_factors: MotionFactorSettings = Field(default_factory=MotionFactorSettings)
    sweep_deskew: Literal["auto", "wheels"] = Field(
        default="auto",
        description="what deskews a LiDAR's sweeps on the first pass: auto = its own odometry where it "
        "agrees with the wheels over the sweep, else the wheel odometry through the guess; wheels = the "
        "wheel odometry through the guess always (a log that turned is then measured again through its "
        "solution, frontend.reseed.turning_sweep_rad). After a square of -90 degree spins in the "
        "simulated room, auto left every sensor's y -3 to -4.8 mm off at 3.1-3.6 sigma and wheels within "
        "0.8 mm, but one depth camera's x 6.2 mm off at 4 sigma (docs/observability.md)",
    )
