"""Simulation scenario models: world, robot (drive + sensors), motion, scenario.

pydantic models with ``extra="forbid"`` (via :class:`calibtool.strict.Strict`), unit-bearing names.
They describe *what* to simulate; :mod:`calibtool.sim.loading` reads them from YAML and reports
errors as :class:`calibtool.errors.SimulationError`. Frames: the world frame has the floor at z = 0;
``base_link`` sits ``base_link_height_m`` above the floor (0 by default: on the floor, below the
wheel-axle centre); sensor mounts are ``T_base_body`` of the sensor body (x forward, y left, z up).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    Discriminator,
    Field,
    SerializerFunctionWrapHandler,
    Tag,
    field_validator,
    model_serializer,
    model_validator,
)

from calibtool.strict import Strict

PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(ge=0, lt=1)]
Reflectivity = Annotated[float, Field(ge=0, le=1)]
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


def _check_interval(
    v: tuple[float, float], name: str, low: float = -math.inf, high: float = math.inf
) -> None:
    lo, hi = v
    if not (low <= lo < hi <= high):
        bounds = " <= ".join(
            [
                *([f"{low}"] if math.isfinite(low) else []),
                "min < max",
                *([f"{high}"] if math.isfinite(high) else []),
            ]
        )
        raise ValueError(f"{name} must be [min, max] with {bounds}, got [{lo}, {hi}]")


class _OptionalKeys(Strict):
    """A model whose optional keys (people, faults) are left out of dumps while at their default.

    The effective world and robot are recorded in every truth file; leaving unused optional keys
    out keeps the records (and the committed samples) of runs without them as they were.
    """

    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ()

    @model_serializer(mode="wrap")
    def _omit_defaults(self, handler: SerializerFunctionWrapHandler) -> Any:
        data = handler(self)
        if isinstance(data, dict):
            fields = type(self).model_fields
            for key in self._OMIT_AT_DEFAULT:
                if getattr(self, key) == fields[key].get_default(call_default_factory=True):
                    data.pop(key, None)
        return data


# ---------------------------------------------------------------------------------------------- world
class BoxSpec(Strict):
    """A box obstacle: centre (3,) m and full size (3,) m in the world, rotated by rpy (URDF order)."""

    type: Literal["box"]
    name: str = ""
    center_m: Vec3
    size_m: tuple[PosFloat, PosFloat, PosFloat]
    rotation_rpy_rad: Vec3 = (0.0, 0.0, 0.0)
    reflectivity: Reflectivity = 0.5


class CylinderSpec(Strict):
    """A vertical cylinder (pillar): centre of its bottom disc (3,) m, radius, height."""

    type: Literal["cylinder"]
    name: str = ""
    base_center_m: Vec3
    radius_m: PosFloat
    height_m: PosFloat
    segments: Annotated[int, Field(ge=8, le=256)] = 32
    reflectivity: Reflectivity = 0.5


class PlaneSpec(Strict):
    """A finite flat rectangle (wall panel, door, board), two-sided.

    ``size_m`` is its extent along ``u = normalize(normal x z)`` (horizontal) and ``v = normal x u``
    (z-axis for a vertical panel; x or y for a horizontal one).
    """

    type: Literal["plane"]
    name: str = ""
    center_m: Vec3
    normal: Vec3
    size_m: tuple[PosFloat, PosFloat]
    reflectivity: Reflectivity = 0.5

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v: Vec3) -> Vec3:
        if math.hypot(*v) < 1e-9:
            raise ValueError("normal must be a non-zero vector")
        return v


ObjectSpec = Annotated[BoxSpec | CylinderSpec | PlaneSpec, Field(discriminator="type")]


class EnclosureSpec(Strict):
    """Four walls around a rectangle: inner size (x, y) m, height, wall thickness, centre (x, y)."""

    size_m: tuple[PosFloat, PosFloat]
    height_m: PosFloat
    center_m: Vec2 = (0.0, 0.0)
    thickness_m: PosFloat = 0.1
    reflectivity: Reflectivity = 0.6


class FloorSpec(Strict):
    """The floor: a horizontal rectangle at z = 0, size (x, y) m around centre (x, y)."""

    size_m: tuple[PosFloat, PosFloat] = (100.0, 100.0)
    center_m: Vec2 = (0.0, 0.0)
    reflectivity: Reflectivity = 0.3


class CeilingSpec(Strict):
    """A ceiling at ``height_m`` above the floor, as large as the floor unless ``size_m`` is given."""

    height_m: PosFloat
    size_m: tuple[PosFloat, PosFloat] | None = None
    center_m: Vec2 | None = None
    reflectivity: Reflectivity = 0.7


class StartPose(Strict):
    """Planar pose of ``base_link`` in the world at t = 0 (this pose is the ``odom`` origin)."""

    xy_m: Vec2 = (0.0, 0.0)
    yaw_rad: float = 0.0


class PersonSpec(Strict):
    """A person walking back and forth on a floor segment: a vertical cylinder standing on the floor.

    Stands at ``start_xy_m`` until ``start_s``, then walks to ``end_xy_m`` at ``speed_mps``, waits
    ``pause_s``, walks back, waits ``pause_s``, and so on. Seen by every sensor (at each ray's own
    time); not an obstacle for the collision check (a person passes through the robot if need be).
    """

    name: str = ""
    start_xy_m: Vec2
    end_xy_m: Vec2
    speed_mps: PosFloat = 1.0
    radius_m: PosFloat = 0.25
    height_m: PosFloat = 1.75
    start_s: NonNegFloat = 0.0
    pause_s: NonNegFloat = 0.0
    reflectivity: Reflectivity = 0.5

    @model_validator(mode="after")
    def _segment(self) -> PersonSpec:
        if math.dist(self.start_xy_m, self.end_xy_m) < 1e-6:
            raise ValueError("start_xy_m and end_xy_m must differ (a person walks a segment)")
        return self


class AreaSpec(Strict):
    """An axis-aligned floor rectangle: corners ``min_xy_m`` and ``max_xy_m`` (world frame)."""

    min_xy_m: Vec2
    max_xy_m: Vec2

    @model_validator(mode="after")
    def _order(self) -> AreaSpec:
        if not all(lo < hi for lo, hi in zip(self.min_xy_m, self.max_xy_m, strict=True)):
            raise ValueError(
                f"area min_xy_m {self.min_xy_m} must be below max_xy_m {self.max_xy_m} in x and y"
            )
        return self


class CrowdSpec(Strict):
    """``count`` people on random segments inside ``area`` (drawn from ``seed``; None = the scenario's).

    Each person's segment end points are uniform in the area (at least ``min_segment_m`` apart), its
    speed and pause uniform in ``speed_mps`` and ``pause_s``. A candidate whose walk comes onto the
    robot's footprint (robot and person discs overlap) is drawn again, up to ``attempts`` times; the
    candidate with the least such time is kept.
    """

    count: Annotated[int, Field(ge=1, le=100)]
    seed: Annotated[int, Field(ge=0)] | None = None
    area: AreaSpec
    speed_mps: tuple[PosFloat, PosFloat] = (0.8, 1.4)
    pause_s: tuple[NonNegFloat, NonNegFloat] = (0.0, 2.0)
    min_segment_m: PosFloat = 1.0
    radius_m: PosFloat = 0.25
    height_m: PosFloat = 1.75
    reflectivity: Reflectivity = 0.5
    attempts: Annotated[int, Field(ge=1, le=1000)] = 30

    @field_validator("speed_mps", "pause_s")
    @classmethod
    def _ranges(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"must be [min, max] with min <= max, got [{v[0]}, {v[1]}]")
        return v


class WorldSpec(_OptionalKeys):
    """An indoor world of static triangle meshes (floor at z = 0) and optional walking people."""

    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ("people", "crowd")

    name: str
    description: str = ""
    floor: FloorSpec = FloorSpec()
    ceiling: CeilingSpec | None = None
    enclosure: EnclosureSpec | None = None
    objects: list[ObjectSpec] = Field(default_factory=list)
    start_pose: StartPose = StartPose()
    people: list[PersonSpec] = Field(default_factory=list)
    crowd: CrowdSpec | None = Field(default=None, description="generated people, added to 'people'")


# ---------------------------------------------------------------------------------------------- robot
class MountSpec(Strict):
    """``T_base_body``: sensor body pose in ``base_link`` (translation m, URDF roll-pitch-yaw rad)."""

    translation_m: Vec3
    rotation_rpy_rad: Vec3 = (0.0, 0.0, 0.0)


class NominalErrorSpec(Strict):
    """How far the hand-measured (/tf_static) extrinsic is from the truth.

    The nominal translation is the true one plus a vector of length ``translation_m`` in a random
    direction; the nominal rotation is the true one rotated by ``rotation_deg`` about a random axis
    (both drawn from the seed).
    """

    translation_m: NonNegFloat = 0.04
    rotation_deg: Annotated[float, Field(ge=0, le=90)] = 3.0


class _SensorBase(_OptionalKeys):
    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ("drop_fraction",)

    topic: str
    frame_id: str
    mount: MountSpec
    rate_hz: Annotated[float, Field(gt=0, le=100)]
    time_offset_s: NonNegFloat = Field(default=0.0, description="first frame time after the log start")
    stamp_error_s: Annotated[float, Field(ge=-1.0, le=1.0)] = Field(
        default=0.0,
        description="header stamp minus the true acquisition time on the odometry clock (a late "
        "driver or a clock offset); the truth's time_offset_s is its negative",
    )
    range_m: tuple[float, float]
    dropout: Fraction = Field(default=0.01, description="probability a return is lost")
    drop_fraction: Fraction = Field(
        default=0.0, description="probability a whole message is lost (not written), seeded"
    )
    quantum_m: NonNegFloat = Field(
        default=2.0**-10,
        description="coordinates are rounded to multiples of this (0 = off); a power of two keeps "
        "float32 tails zero so zstd compresses the clouds",
    )
    nominal_error: NominalErrorSpec | None = Field(default=None, description="None = the robot's")
    nominal: MountSpec | None = Field(default=None, description="explicit /tf_static pose (body frame)")

    @field_validator("range_m")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        _check_interval(v, "range_m", low=0.0)
        return v

    @field_validator("topic")
    @classmethod
    def _topic(cls, v: str) -> str:
        if not v.startswith("/"):
            raise ValueError(f"topic must start with '/', got {v!r}")
        return v


class LidarSpec(_SensorBase):
    """A spinning multi-beam 3D LiDAR (RE05-like by default).

    ``beams`` elevations spread uniformly over ``elevation_deg``; ``azimuth_steps`` columns per
    360° sweep, each column cast from the sensor pose at its own time (motion distortion). One
    message per sweep, header stamp = sweep start, log time = sweep end; per-point field ``t`` is
    the uint32 ns offset from the stamp (left out with ``point_time_field: false``, the sweep still
    motion-distorted). Range noise is Gaussian, sigma ``range_noise_m``.
    """

    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ("drop_fraction", "point_time_field")

    type: Literal["lidar"]
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 10.0
    range_m: tuple[float, float] = (0.3, 30.0)
    beams: Annotated[int, Field(ge=1, le=256)] = 16
    elevation_deg: tuple[float, float] = (-30.0, 30.0)
    azimuth_steps: Annotated[int, Field(ge=8, le=8192)] = 900
    range_noise_m: NonNegFloat = 0.012
    organized: bool = Field(default=False, description="beams x columns with NaN, else returns only")
    point_time_field: bool = Field(default=True, description="write the per-point time field 't'")

    @field_validator("elevation_deg")
    @classmethod
    def _elev(cls, v: tuple[float, float]) -> tuple[float, float]:
        _check_interval(v, "elevation_deg", -90.0, 90.0)
        return v


class RgbdSpec(_SensorBase):
    """A depth camera giving organized clouds (Kinect-One-like by default).

    Pinhole grid of ``resolution`` = (width, height) pixels over ``fov_deg`` = (horizontal,
    vertical). With ``optical`` the cloud frame is the optical frame (z forward, x right, y down):
    ``T_base_frame = T_base_body @ T_body_optical``. Depth noise sigma = ``depth_noise_per_m`` *
    z^2 (m, z in m); depths outside ``range_m`` and dropped pixels are NaN.
    """

    type: Literal["rgbd"]
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 8.0
    range_m: tuple[float, float] = (0.5, 4.5)
    fov_deg: tuple[Annotated[float, Field(gt=0, lt=170)], Annotated[float, Field(gt=0, lt=170)]] = (
        70.0,
        60.0,
    )
    resolution: tuple[Annotated[int, Field(ge=2, le=2048)], Annotated[int, Field(ge=2, le=2048)]] = (80, 60)
    depth_noise_per_m: NonNegFloat = Field(default=0.0015, description="sigma_z = this * z^2")
    optical: bool = True


#: the 2D laser presets: the values a ``preset`` gives the keys a sensor leaves out
LASER2D_PRESETS: dict[str, dict[str, Any]] = {
    # Hokuyo UTM-30LX-like: 1081 beams over 270 deg, 0.1-30 m, 40 Hz (1440 steps per mirror turn)
    "hokuyo_utm30lx": {
        "rate_hz": 40.0,
        "fov_deg": 270.0,
        "increment_deg": 0.25,
        "range_m": (0.1, 30.0),
        "range_noise_m": 0.01,
    },
    # low-cost 360 deg triangulation scanner (RPLIDAR-like): 360 beams, 0.15-5 m, 5 Hz
    "lowcost_360": {
        "rate_hz": 5.0,
        "fov_deg": 360.0,
        "increment_deg": 1.0,
        "range_m": (0.15, 5.0),
        "range_noise_m": 0.02,
    },
}
Laser2dPreset = Literal["hokuyo_utm30lx", "lowcost_360"]
_LASER2D_DEFAULT_PRESET: Laser2dPreset = "hokuyo_utm30lx"


class Laser2dSpec(_SensorBase):
    """A 2D laser scanner writing ``sensor_msgs/LaserScan`` (Hokuyo UTM-30LX-like by default).

    ``preset`` fills every key left out from :data:`LASER2D_PRESETS` (``hokuyo_utm30lx``: 270°,
    0.25°, 0.1-30 m, 40 Hz; ``lowcost_360``: 360°, 1°, 0.15-5 m, 5 Hz); keys given win. The beams
    lie in the sensor's x-y plane (horizontal unless ``mount`` tilts it), centred on its x axis:
    beam i at angle ``-fov/2 + i * increment``, counter-clockwise, ``fov/increment + 1`` beams
    (``fov/increment`` for 360°, no beam twice). The mirror turns once per ``1/rate_hz``: beam i is
    cast at ``stamp + i * time_increment``, ``time_increment = increment/360° / rate_hz``, from
    the pose of that time (so a moving scan is distorted and deskewing matters). Header stamp =
    first beam, log time = last beam. No return (nothing hit, beyond ``range_m``, dropout) is +inf,
    too close is -inf (REP 117); ``no_return: above_max`` writes the smallest float32 above
    range_max instead for both, as older drivers do. Range noise is Gaussian, sigma
    ``range_noise_m``; ranges are rounded to multiples of ``quantum_m``.
    """

    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ("drop_fraction",)

    type: Literal["laser2d"]
    preset: Laser2dPreset = _LASER2D_DEFAULT_PRESET
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 40.0
    range_m: tuple[float, float] = (0.1, 30.0)
    fov_deg: Annotated[float, Field(gt=0, le=360)] = 270.0
    increment_deg: Annotated[float, Field(gt=0, le=10)] = 0.25
    range_noise_m: NonNegFloat = 0.01
    intensities: bool = Field(default=True, description="write intensities (else an empty array)")
    no_return: Literal["inf", "above_max"] = Field(
        default="inf", description="inf: +inf no return, -inf too close (REP 117); above_max: above range_max"
    )

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        preset = data.get("preset", _LASER2D_DEFAULT_PRESET)
        if preset not in LASER2D_PRESETS:
            return data  # the Literal reports it with the known names
        return {**LASER2D_PRESETS[preset], **data}

    @model_validator(mode="after")
    def _beams(self) -> Laser2dSpec:
        steps = self.fov_deg / self.increment_deg
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ValueError(
                f"fov_deg {self.fov_deg} must be a whole number of increment_deg {self.increment_deg}"
            )
        return self

    @property
    def n_beams(self) -> int:
        """Beams per scan: ``fov/increment + 1``, or ``fov/increment`` for a full turn."""
        steps = round(self.fov_deg / self.increment_deg)
        return steps if self.fov_deg == 360.0 else steps + 1


SensorSpec = Annotated[LidarSpec | RgbdSpec | Laser2dSpec, Field(discriminator="type")]


class WheelBiasSpec(Strict):
    """True wheel geometry relative to the nominal one: ``true = nominal * (1 + frac)``."""

    left_radius_frac: Annotated[float, Field(gt=-0.5, lt=0.5)] = 0.005
    right_radius_frac: Annotated[float, Field(gt=-0.5, lt=0.5)] = -0.003
    track_frac: Annotated[float, Field(gt=-0.5, lt=0.5)] = 0.01


class EncoderSpec(Strict):
    """Wheel encoders: quantization and a multiplicative noise on each increment (slip-like)."""

    ticks_per_rev: Annotated[int, Field(ge=16)] = 4096
    increment_noise_frac: NonNegFloat = Field(
        default=0.002, description="sigma of the relative error of each sampled wheel-angle increment"
    )


class SlipBurstSpec(Strict):
    """A wheel-slip burst: for ``duration_s`` from ``start_s`` each wheel's encoder increments are
    multiplied by ``1 + frac`` (a wheel spinning on the floor: > 0; skidding: < 0) while the true
    motion is unchanged."""

    start_s: NonNegFloat
    duration_s: PosFloat
    left_frac: Annotated[float, Field(ge=-1, le=10)] = 0.0
    right_frac: Annotated[float, Field(ge=-1, le=10)] = 0.0


class SlipSpec(Strict):
    """``count`` generated slip bursts of ``duration_s``, drawn from ``seed`` (None = the scenario's).

    The recording is cut into ``count`` equal slots and one burst starts uniformly inside each slot
    (so bursts never overlap); each wheel's ``frac`` is uniform in [0, ``max_frac``].
    """

    count: Annotated[int, Field(ge=1, le=1000)]
    duration_s: PosFloat
    max_frac: Annotated[float, Field(gt=0, le=10)]
    seed: Annotated[int, Field(ge=0)] | None = None


class DriveSpec(_OptionalKeys):
    """Differential drive: nominal geometry (what the odometry uses), true bias, encoders, topics.

    Optional faults: ``slip_bursts`` (and generated ``slip``) corrupt the encoder readings, hence the
    odometry, /tf and joint states; ``drop_fraction`` loses /odom, /tf and /joint_states messages,
    each topic independently. ``publish_odometry: false`` (with ``publish_tf``) leaves the
    nav_msgs/Odometry topic out: the same wheel odometry is then on /tf only.
    """

    _OMIT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ("slip_bursts", "slip", "drop_fraction", "publish_odometry")

    wheel_radius_m: PosFloat = 0.2413
    track_width_m: PosFloat = 0.5382
    bias: WheelBiasSpec = WheelBiasSpec()
    encoder: EncoderSpec = EncoderSpec()
    left_joint: str = "left_wheel_joint"
    right_joint: str = "right_wheel_joint"
    rate_hz: Annotated[float, Field(gt=0, le=1000)] = 50.0
    odom_topic: str = "/odom"
    joint_state_topic: str = "/joint_states"
    publish_tf: bool = Field(default=True, description="odom -> base_link on /tf at rate_hz")
    publish_odometry: bool = Field(
        default=True,
        description="nav_msgs/Odometry on odom_topic; false with publish_tf: the odometry is on /tf only",
    )
    slip_bursts: list[SlipBurstSpec] = Field(default_factory=list)
    slip: SlipSpec | None = Field(default=None, description="generated slip bursts, added to slip_bursts")
    drop_fraction: Fraction = Field(
        default=0.0, description="probability each /odom, /tf and /joint_states message is lost, seeded"
    )

    @model_validator(mode="after")
    def _some_odometry(self) -> DriveSpec:
        if not (self.publish_odometry or self.publish_tf):
            raise ValueError(
                "publish_odometry and publish_tf are both false: the log would hold no odometry;"
                " set one of them true"
            )
        return self


class RobotSpec(Strict):
    """A wheeled robot: frames, footprint, drive and a named set of sensors."""

    name: str
    description: str = ""
    base_frame: str = "base_link"
    odom_frame: str = "odom"
    base_link_height_m: NonNegFloat = Field(default=0.0, description="base_link origin above the floor")
    footprint_frame: str | None = Field(
        default=None,
        description="REP-120: publish this frame on the floor below base_link (base_footprint -> "
        "base_link in /tf_static) and give the odometry for it; None: odometry of base_frame",
    )
    footprint_radius_m: PosFloat = 0.4
    drive: DriveSpec = DriveSpec()
    nominal_error: NominalErrorSpec = NominalErrorSpec()
    sensors: dict[str, SensorSpec]

    @field_validator("sensors")
    @classmethod
    def _names(cls, v: dict[str, Any]) -> dict[str, Any]:
        if not v:
            raise ValueError("a robot needs at least one sensor")
        for name in v:
            if not name or not all(c.isalnum() or c in "_-" for c in name):
                raise ValueError(f"sensor name must be letters, digits, '_' or '-', got {name!r}")
        frames = [s.frame_id for s in v.values()]
        dup = sorted({f for f in frames if frames.count(f) > 1})
        if dup:
            raise ValueError(f"sensor frame_ids must be unique, repeated: {', '.join(dup)}")
        return v


# ---------------------------------------------------------------------------------------------- motion
class LimitsSpec(Strict):
    """Velocity and acceleration limits of base_link (absolute values)."""

    v_max_mps: PosFloat
    w_max_radps: PosFloat
    a_max_mps2: PosFloat
    alpha_max_radps2: PosFloat


def _nonzero(v: float, name: str) -> float:
    if v == 0 or not math.isfinite(v):
        raise ValueError(f"{name} must be finite and non-zero")
    return v


class StraightSpec(Strict):
    """Drive ``distance_m`` along x of base_link (negative = backwards)."""

    distance_m: float
    v_mps: PosFloat | None = Field(default=None, description="cruise speed cap, <= v_max_mps")

    @field_validator("distance_m")
    @classmethod
    def _d(cls, v: float) -> float:
        return _nonzero(v, "distance_m")


class SpinSpec(Strict):
    """Turn in place by ``angle_rad`` (positive = counter-clockwise, to the left)."""

    angle_rad: float
    w_radps: PosFloat | None = Field(default=None, description="cruise rate cap, <= w_max_radps")

    @field_validator("angle_rad")
    @classmethod
    def _a(cls, v: float) -> float:
        return _nonzero(v, "angle_rad")


class ArcSpec(Strict):
    """Drive forward on a circle of ``radius_m`` through ``angle_rad`` (positive = turning left)."""

    radius_m: PosFloat
    angle_rad: float
    v_mps: PosFloat | None = None

    @field_validator("angle_rad")
    @classmethod
    def _a(cls, v: float) -> float:
        return _nonzero(v, "angle_rad")


class FigureEightSpec(Strict):
    """``loops`` figure-eights: a full left circle then a full right circle of ``radius_m``.

    Driven without stopping at the crossing; the curvature flips over a short clothoid-like
    transition so the angular acceleration stays within the limit.
    """

    radius_m: PosFloat
    loops: Annotated[int, Field(ge=1, le=100)] = 1
    v_mps: PosFloat | None = None


class BackAndForthSpec(Strict):
    """``repeats`` times: forward ``distance_m``, stop, back ``distance_m``, stop."""

    distance_m: PosFloat
    repeats: Annotated[int, Field(ge=1, le=1000)] = 1
    v_mps: PosFloat | None = None


class WaitSpec(Strict):
    """Stand still for ``duration_s``."""

    duration_s: PosFloat


PRIMITIVE_MODELS: dict[str, type[Strict]] = {
    "straight": StraightSpec,
    "spin": SpinSpec,
    "arc": ArcSpec,
    "figure_eight": FigureEightSpec,
    "back_and_forth": BackAndForthSpec,
    "wait": WaitSpec,
}
KNOWN_PRIMITIVES: tuple[str, ...] = tuple(PRIMITIVE_MODELS)


class StraightItem(Strict):
    straight: StraightSpec


class SpinItem(Strict):
    spin: SpinSpec


class ArcItem(Strict):
    arc: ArcSpec


class FigureEightItem(Strict):
    figure_eight: FigureEightSpec


class BackAndForthItem(Strict):
    back_and_forth: BackAndForthSpec


class WaitItem(Strict):
    wait: WaitSpec


def _primitive_tag(v: Any) -> str | None:
    if isinstance(v, dict) and len(v) == 1:
        return str(next(iter(v)))
    if isinstance(v, Strict):
        return next(iter(type(v).model_fields))
    return None


PrimitiveItem = Annotated[
    Annotated[StraightItem, Tag("straight")]
    | Annotated[SpinItem, Tag("spin")]
    | Annotated[ArcItem, Tag("arc")]
    | Annotated[FigureEightItem, Tag("figure_eight")]
    | Annotated[BackAndForthItem, Tag("back_and_forth")]
    | Annotated[WaitItem, Tag("wait")],
    Discriminator(_primitive_tag),
]


def primitive_of(item: Strict) -> tuple[str, Any]:
    """(kind, parameters) of one ``primitives:`` entry."""
    kind = next(iter(type(item).model_fields))
    return kind, getattr(item, kind)


class MotionSpec(Strict):
    """A motion program for base_link: ``primitives`` or a timed velocity ``schedule``.

    ``schedule`` rows are ``[t_s, v_mps, w_radps]``, t from 0 strictly increasing; the velocity is
    piecewise LINEAR between rows and the motion ends at the last row.
    """

    name: str = ""
    description: str = ""
    limits: LimitsSpec
    primitives: list[PrimitiveItem] | None = None
    schedule: list[tuple[float, float, float]] | None = None

    @field_validator("primitives", mode="before")
    @classmethod
    def _known_kinds(cls, v: Any) -> Any:
        if not isinstance(v, list):
            return v
        for i, item in enumerate(v):
            if not isinstance(item, dict) or len(item) != 1:
                raise ValueError(
                    f"primitives[{i}] must be a mapping with one key, the primitive kind (e.g."
                    f" '- spin: {{angle_rad: 3.14}}'), got {item!r}"
                )
            kind = next(iter(item))
            if kind not in PRIMITIVE_MODELS:
                raise ValueError(
                    f"primitives[{i}]: unknown primitive {kind!r};"
                    f" known primitives: {', '.join(KNOWN_PRIMITIVES)}"
                )
            if item[kind] is None:
                raise ValueError(f"primitives[{i}]: {kind} needs its parameters")
        return v

    @model_validator(mode="after")
    def _one_program(self) -> MotionSpec:
        if (self.primitives is None) == (self.schedule is None):
            raise ValueError("a motion needs exactly one of 'primitives' or 'schedule'")
        if self.primitives is not None:
            if not self.primitives:
                raise ValueError("primitives must not be empty")
            self._check_caps()
        if self.schedule is not None:
            self._check_schedule()
        return self

    def _check_caps(self) -> None:
        lim = self.limits
        for i, item in enumerate(self.primitives or []):
            kind, p = primitive_of(item)
            v_cap = getattr(p, "v_mps", None)
            w_cap = getattr(p, "w_radps", None)
            if v_cap is not None and v_cap > lim.v_max_mps:
                raise ValueError(
                    f"primitives[{i}] ({kind}): v_mps {v_cap} exceeds limits.v_max_mps {lim.v_max_mps}"
                )
            if w_cap is not None and w_cap > lim.w_max_radps:
                raise ValueError(
                    f"primitives[{i}] ({kind}): w_radps {w_cap} exceeds limits.w_max_radps {lim.w_max_radps}"
                )

    def _check_schedule(self) -> None:
        rows = self.schedule or []
        lim = self.limits
        if len(rows) < 2:
            raise ValueError("schedule needs at least two rows [t_s, v_mps, w_radps]")
        if rows[0][0] != 0:
            raise ValueError(f"schedule must start at t_s = 0, starts at {rows[0][0]}")
        tol = 1e-9
        for i, (t, v, w) in enumerate(rows):
            if abs(v) > lim.v_max_mps + tol or abs(w) > lim.w_max_radps + tol:
                raise ValueError(
                    f"schedule row {i} [{t}, {v}, {w}] exceeds limits v_max_mps {lim.v_max_mps} /"
                    f" w_max_radps {lim.w_max_radps}"
                )
            if i == 0:
                continue
            t0, v0, w0 = rows[i - 1]
            dt = t - t0
            if dt <= 0:
                raise ValueError(f"schedule times must increase strictly: row {i} t_s {t} after {t0}")
            if abs(v - v0) / dt > lim.a_max_mps2 * (1 + 1e-6) + tol:
                raise ValueError(
                    f"schedule rows {i - 1}->{i}: linear acceleration {abs(v - v0) / dt:.3f} m/s^2"
                    f" exceeds limits.a_max_mps2 {lim.a_max_mps2}; spread the change over more time"
                )
            if abs(w - w0) / dt > lim.alpha_max_radps2 * (1 + 1e-6) + tol:
                raise ValueError(
                    f"schedule rows {i - 1}->{i}: angular acceleration {abs(w - w0) / dt:.3f} rad/s^2"
                    f" exceeds limits.alpha_max_radps2 {lim.alpha_max_radps2};"
                    " spread the change over more time"
                )


# ---------------------------------------------------------------------------------------------- scenario
def _default_formats() -> list[Literal["mcap", "bag", "db3"]]:
    return ["mcap"]


class ScenarioSpec(Strict):
    """One simulated recording: world + robot + motion + seed (names or paths relative to this file)."""

    name: str
    description: str = ""
    world: str
    robot: str
    motion: str
    duration_s: PosFloat | None = Field(
        default=None, description="recording length; longer than the motion = stand still, shorter = cut"
    )
    seed: Annotated[int, Field(ge=0)] = 0
    formats: list[Literal["mcap", "bag", "db3"]] = Field(default_factory=_default_formats)
    start_pose: StartPose | None = Field(default=None, description="None = the world's start_pose")
    robot_overrides: dict[str, Any] = Field(
        default_factory=dict, description="merged into the robot YAML before validation (e.g. sensor rates)"
    )
    world_overrides: dict[str, Any] = Field(
        default_factory=dict, description="merged into the world YAML before validation (e.g. people)"
    )
    truth_rate_hz: Annotated[float, Field(gt=0, le=1000)] = 100.0
    check_collisions: bool = True
    compression_level: Annotated[int, Field(ge=1, le=22)] | None = Field(
        default=None, description="zstd level of mcap chunks (None = 1, fast)"
    )
    bag_compression: Literal["lz4", "bz2"] | None = Field(default="lz4", description="ROS 1 bag chunks")

    @field_validator("formats")
    @classmethod
    def _formats(cls, v: list[str]) -> list[str]:
        if not v or len(set(v)) != len(v):
            raise ValueError("formats must be a non-empty list without repeats")
        return v
