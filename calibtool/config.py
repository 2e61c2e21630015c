"""Configuration: pydantic models, ``extra="forbid"`` on every one, unit-bearing names.

One root, :class:`CalibConfig`, with a section per area. ``load_config`` is the only place defaults
are derived; every run writes the effective config (``dump_config``) next to its results.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from calibtool.errors import ConfigError, one_line
from calibtool.files import load_yaml
from calibtool.frontend.settings import FrontendConfig
from calibtool.planning.settings import PlanningConfig
from calibtool.solver.settings import SolverConfig
from calibtool.strict import Strict

PositiveFloat = Annotated[float, Field(gt=0)]


class DiffDriveNominal(Strict):
    """Nominal wheel geometry for the ``diff_drive`` odometry model (from JointState).

    ``track_width_m`` also sizes ``twist_scale``'s forward drift while turning (docs/formats.md).
    """

    left_joint: str = "left_wheel_joint"
    right_joint: str = "right_wheel_joint"
    wheel_radius_m: PositiveFloat = 0.2413
    track_width_m: PositiveFloat = 0.5382


class OdometryConfig(Strict):
    """Where the wheel odometry comes from and how its bias is modelled.

    ``twist_scale``: ``nav_msgs/Odometry`` on ``topic``; bias = linear and angular scale factors.
    ``diff_drive``: ``sensor_msgs/JointState`` on ``joint_state_topic``; bias = left and right wheel
    radius and track width, around the nominal values in ``diff_drive``.
    ``source``: where the odometry poses come from: ``topic`` (nav_msgs/Odometry), ``tf`` (the
    ``robot.odom_frame -> robot.base_frame`` chain on ``/tf``), ``auto`` (the topic when the log has
    one, else TF).
    """

    model: Literal["twist_scale", "diff_drive"] = "twist_scale"
    source: Literal["auto", "topic", "tf"] = Field(
        default="auto", description="odometry poses: topic, tf (odom_frame -> base_frame), auto"
    )
    topic: str | None = Field(default=None, description="nav_msgs/Odometry topic; None = the only one")
    joint_state_topic: str | None = Field(default=None, description="JointState topic for diff_drive")
    diff_drive: DiffDriveNominal = DiffDriveNominal()
    prior_sigma_scale: PositiveFloat = Field(
        default=0.05, description="prior sigma of each scale (1 = 100 %)"
    )
    prior_sigma_curvature_radpm: PositiveFloat = Field(
        default=0.05, description="prior sigma of the twist_scale curvature bias, rad per metre"
    )
    prior_sigma_geometry_m: PositiveFloat = Field(
        default=0.01, description="prior sigma, wheel radii and track"
    )


class RobotConfig(Strict):
    """The robot's base and odometry frames and its wheel odometry."""

    base_frame: str = "base_link"
    odom_frame: str = "odom"
    odometry: OdometryConfig = OdometryConfig()


class InitialGuess(Strict):
    """A sensor's starting extrinsic: from the log's ``/tf_static`` (or ``/tf``), or given here."""

    source: Literal["tf", "given"] = "tf"
    translation_m: tuple[float, float, float] | None = None
    rotation_rpy_rad: tuple[float, float, float] | None = None

    @model_validator(mode="after")
    def _given_needs_values(self) -> InitialGuess:
        if self.source == "given" and (self.translation_m is None or self.rotation_rpy_rad is None):
            raise ValueError("initial_guess with source 'given' needs translation_m and rotation_rpy_rad")
        return self


class PriorSigma(Strict):
    """Prior standard deviations on an extrinsic, around its initial guess."""

    translation_m: PositiveFloat = 0.2
    rotation_rad: PositiveFloat = 0.2


class TimeOffsetConfig(Strict):
    """The sensor's clock offset against the odometry: it saw the world at odometry time
    ``header.stamp + time_offset_s``. Estimated by default, around ``initial_s``."""

    estimate: bool = Field(default=True, description="false holds the offset at initial_s")
    initial_s: float = Field(default=0.0, description="start and prior mean, seconds")
    prior_sigma_s: PositiveFloat = Field(default=0.1, description="prior sigma, seconds")
    range_s: Annotated[float, Field(gt=0, le=2.0)] = Field(
        default=0.25, description="the offset is searched within initial_s +- range_s"
    )


class SensorConfig(Strict):
    """One sensor: a 3D one giving ``sensor_msgs/PointCloud2`` (lidar, rgbd) or a 2D laser giving
    ``sensor_msgs/LaserScan`` (laser2d: ``solve`` calibrates its x, y and yaw; z, roll, pitch held)."""

    name: str
    topic: str
    type: Literal["lidar", "rgbd", "laser2d"]
    frame_id: str | None = Field(default=None, description="None = the clouds' header.frame_id")
    initial_guess: InitialGuess = InitialGuess()
    prior_sigma: PriorSigma = PriorSigma()
    time_offset: TimeOffsetConfig = TimeOffsetConfig()

    @field_validator("name")
    @classmethod
    def _name_is_identifier(cls, v: str) -> str:
        if not v or not all(c.isalnum() or c in "_-" for c in v):
            raise ValueError(f"sensor name must be letters, digits, '_' or '-', got {v!r}")
        return v


class CalibConfig(Strict):
    """Root of the calibtool configuration."""

    robot: RobotConfig = RobotConfig()
    sensors: list[SensorConfig] = Field(default_factory=list, description="empty = guessed from the log")
    frontend: FrontendConfig = Field(default_factory=FrontendConfig)
    solver: SolverConfig = Field(default_factory=SolverConfig)
    planning: PlanningConfig = Field(default_factory=PlanningConfig)
    seed: int = Field(default=0, description="seed of every random choice (RANSAC, sampling)")

    @field_validator("sensors")
    @classmethod
    def _unique_names(cls, v: list[SensorConfig]) -> list[SensorConfig]:
        names = [s.name for s in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"sensor names must be unique, repeated: {', '.join(dup)}")
        return v


def _format_validation_error(err: ValidationError, source: str) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown key '{loc}'")
        else:
            parts.append(f"'{loc}': {e['msg']}")
    return one_line(
        f"invalid config {source}: " + "; ".join(parts) + " (see `calibtool config dump` for every key)"
    )


def config_from_dict(data: dict[str, Any] | None, source: str = "<dict>") -> CalibConfig:
    """Validate plain data into a :class:`CalibConfig`, raising :class:`ConfigError`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config {source} must be a YAML mapping at top level, found {type(data).__name__}")
    try:
        return CalibConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(err, source)) from err


def load_config(path: Path | str | None) -> CalibConfig:
    """Load and validate a YAML config; ``None`` gives the defaults."""
    if path is None:
        return CalibConfig()
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p} not found; pass an existing YAML file (see configs/)")
    return config_from_dict(load_yaml(p, "config", ConfigError), str(p))


def dump_config(cfg: CalibConfig) -> str:
    """The config as YAML text (plain data, loadable by :func:`load_config`)."""
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


def describe_config() -> str:
    """Defaults as YAML with a comment per field giving its meaning (for ``config dump``)."""
    lines: list[str] = []

    def walk(model: BaseModel, indent: int) -> None:
        for name, f in type(model).model_fields.items():
            value = getattr(model, name)
            desc = f" # {f.description}" if f.description else ""
            pad = "  " * indent
            if isinstance(value, BaseModel):
                lines.append(f"{pad}{name}:{desc}")
                walk(value, indent + 1)
            else:
                plain = (
                    [v.model_dump(mode="json") if isinstance(v, BaseModel) else v for v in value]
                    if (isinstance(value, list))
                    else value
                )
                text = yaml.safe_dump(plain, default_flow_style=True, width=10_000).strip()
                if text.endswith("..."):
                    text = text[:-3].strip()
                lines.append(f"{pad}{name}: {text}{desc}")

    walk(CalibConfig(), 0)
    lines.append("# sensors: list of entries like:")
    example = SensorConfig(name="lidar", topic="/points", type="lidar")
    for ln in yaml.safe_dump([example.model_dump(mode="json")], sort_keys=False).splitlines():
        lines.append("#   " + ln)
    return "\n".join(lines) + "\n"
