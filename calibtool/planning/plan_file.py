"""``PLAN.yaml``: the next drive ``plan-next`` proposes, versioned (``schema_version: 1``); docs/formats.md.

A plan is also a motion file: ``calibtool simulate --motion PLAN.yaml`` drives its ``primitives``
under its ``limits`` (the primitives are the authority; ``schedule`` is the same motion as a
piecewise-linear velocity schedule, for a controller that takes one). Reading checks that the parts
agree: the primitives are a valid motion lasting ``duration_s``, the schedule and the steps end
there, a ``converged`` or ``no_gain`` plan drives nothing.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from calibtool.errors import ConfigError, one_line
from calibtool.files import load_yaml, write_atomic
from calibtool.planning.settings import CostName
from calibtool.sim.motion import motion_duration_s
from calibtool.sim.specs import LimitsSpec, MotionSpec
from calibtool.strict import Strict

SCHEMA_VERSION = 1
PlanStatus = Literal["plan", "converged", "no_gain"]
#: a sensor's sigma keys in result.json's layout (m, rad; time_offset_s in s and optional)
SENSOR_SIGMA_KEYS: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw", "time_offset_s")
_REQUIRED_SENSOR_KEYS = SENSOR_SIGMA_KEYS[:6]
#: end times agree to this, s
_TIME_TOL_S = 1e-6
NonNegFloat = Annotated[float, Field(ge=0)]


class Bottleneck(Strict):
    """The parameter that limits the calibration most (a ``name.param`` label) and why."""

    parameter: str
    reason: str


class PlanStart(Strict):
    """Where the plan starts: base_link's pose in the ``odom`` frame of ``log`` (its last pose)."""

    log: str
    frame: Literal["odom"] = "odom"
    xy_m: tuple[float, float]
    yaw_rad: float


class PlanStep(Strict):
    """One chosen primitive: its library label, the time it ends (s from the plan's start) and the
    predicted sigma per parameter label once it has been driven."""

    primitive: str
    end_s: NonNegFloat
    sigma: dict[str, NonNegFloat]


class SensorSigma(Strict):
    """``sigma`` of one sensor: x, y, z (m), roll, pitch, yaw (rad) and optionally time_offset_s (s)."""

    sigma: dict[str, NonNegFloat]

    @field_validator("sigma")
    @classmethod
    def _keys(cls, v: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(v) - set(SENSOR_SIGMA_KEYS))
        missing = [k for k in _REQUIRED_SENSOR_KEYS if k not in v]
        if unknown or missing:
            raise ValueError(
                f"sensor sigma needs {', '.join(_REQUIRED_SENSOR_KEYS)} (and optionally time_offset_s);"
                + (f" unknown: {', '.join(unknown)}" if unknown else "")
                + (f" missing: {', '.join(missing)}" if missing else "")
            )
        return v


class OdometrySigma(Strict):
    """``sigma`` of the odometry bias parameters (the model's own names, e.g. linear_scale)."""

    sigma: dict[str, NonNegFloat]


class SigmaSet(Strict):
    """Sigmas in result.json's layout: ``sensors.<name>.sigma.<param>`` and ``odometry.sigma.<param>``."""

    sensors: dict[str, SensorSigma]
    odometry: OdometrySigma | None = None

    def labels(self) -> dict[str, float]:
        """The sigmas by parameter label (``kinect.x``, ``odometry.linear_scale``), as data_sigma."""
        out = {f"{name}.{k}": v for name, s in self.sensors.items() for k, v in s.sigma.items()}
        if self.odometry is not None:
            out.update({f"odometry.{k}": v for k, v in self.odometry.sigma.items()})
        return out


class PlanFile(Strict):
    """The whole of PLAN.yaml (docs/formats.md). Units: m, rad, s."""

    schema_version: Literal[1]
    status: PlanStatus
    bottleneck: Bottleneck | None
    start: PlanStart
    limits: LimitsSpec
    primitives: list[dict[str, dict[str, Any]]]
    schedule: list[tuple[float, float, float]]
    duration_s: NonNegFloat
    distance_m: NonNegFloat
    steps: list[PlanStep]
    current: SigmaSet
    predicted: SigmaSet
    cost: CostName
    tolerances: dict[str, Annotated[float, Field(gt=0)]]

    @model_validator(mode="after")
    def _consistent(self) -> PlanFile:
        if self.status != "plan":
            driven = {
                "primitives": bool(self.primitives),
                "schedule": bool(self.schedule),
                "steps": bool(self.steps),
                "duration_s": self.duration_s != 0,
                "distance_m": self.distance_m != 0,
            }
            bad = [k for k, v in driven.items() if v]
            if bad:
                raise ValueError(f"a {self.status} plan drives nothing: {', '.join(bad)} must be empty or 0")
            return self
        if not self.primitives or not self.schedule or not self.steps:
            raise ValueError("a plan needs primitives, schedule and steps")
        motion = self.motion_spec()
        duration = motion_duration_s(motion)
        if abs(duration - self.duration_s) > _TIME_TOL_S:
            raise ValueError(f"duration_s {self.duration_s} differs from the primitives' {duration:.6f} s")
        try:
            MotionSpec(limits=self.limits, schedule=self.schedule)
        except ValidationError as err:
            raise ValueError(one_line(f"schedule: {_errors(err)}")) from None
        for what, end in (("schedule", self.schedule[-1][0]), ("steps", self.steps[-1].end_s)):
            if abs(end - self.duration_s) > _TIME_TOL_S:
                raise ValueError(f"{what} end at {end} s, not at duration_s {self.duration_s}")
        ends = [s.end_s for s in self.steps]
        if any(b < a for a, b in itertools.pairwise(ends)):
            raise ValueError(f"steps' end_s must not decrease, got {ends}")
        return self

    def motion_spec(self, name: str = "plan") -> MotionSpec:
        """The motion ``simulate`` drives: the primitives under the limits.

        Raises:
            ConfigError: the plan drives nothing (status converged or no_gain).
            ValueError: the primitives are not a valid motion (only while validating).
        """
        if not self.primitives:
            raise ConfigError(
                f"plan {name} has status {self.status}: it drives nothing "
                f"({self.bottleneck.reason if self.bottleneck else 'no drive reduces the uncertainty'}); "
                "plan again after new data, or give a motion file"
            )
        try:
            return MotionSpec(name=name, limits=self.limits, primitives=self.primitives)  # type: ignore[arg-type]
        except ValidationError as err:
            raise ValueError(one_line(f"primitives: {_errors(err)}")) from None


def _errors(err: ValidationError) -> str:
    """The errors on one line, each with its key (a primitive's repeated kind tag dropped)."""
    parts = []
    for e in err.errors():
        loc_parts: list[str] = []
        for p in (str(x) for x in e["loc"]):
            if not (loc_parts and loc_parts[-1] == p):
                loc_parts.append(p)
        loc = ".".join(loc_parts)
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown key '{loc}'")
        else:
            parts.append(f"'{loc}': {msg}" if loc else msg)
    return "; ".join(parts)


def is_plan_mapping(data: Any) -> bool:
    """Whether a YAML mapping is a plan file (``schema_version`` and ``primitives``/``schedule``)."""
    return (
        isinstance(data, dict) and "schema_version" in data and ("primitives" in data or "schedule" in data)
    )


def plan_from_mapping(data: Any, source: str = "<plan mapping>") -> PlanFile:
    """Validate plain data as a plan, raising :class:`ConfigError` (one line naming the keys)."""
    if not isinstance(data, dict):
        raise ConfigError(f"plan {source} must be a YAML mapping at top level, found {type(data).__name__}")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ConfigError(
            f"plan {source} has schema_version {version!r}; this calibtool reads schema_version "
            f"{SCHEMA_VERSION} (plan again with this version's plan-next)"
        )
    try:
        return PlanFile.model_validate(data)
    except ValidationError as err:
        raise ConfigError(one_line(f"invalid plan {source}: {_errors(err)} (see docs/formats.md)")) from err


def read_plan_file(path: Path | str) -> PlanFile:
    """Read and check a PLAN.yaml, raising :class:`ConfigError` with a one-line reason."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"plan file {p} not found; pass the PLAN.yaml written by plan-next")
    return plan_from_mapping(load_yaml(p, "plan file", ConfigError), str(p))


def dump_plan(plan: PlanFile) -> str:
    """The plan as YAML text (plain data; :func:`read_plan_file` reads it back equal)."""
    return yaml.safe_dump(plan.model_dump(mode="json"), sort_keys=False, allow_unicode=True)


def write_plan_file(path: Path | str, plan: PlanFile) -> Path:
    """Write ``plan`` to ``path`` atomically (a temporary file in the same directory, then renamed);
    an existing file is replaced. Raises :class:`OutputError` when it cannot be written."""
    return write_atomic(path, dump_plan(plan), "plan file")
