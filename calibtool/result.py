"""The calibration result record, its ``result.json`` form, and the ``calibration.yaml`` layout.

:class:`CalibrationResult` carries everything one ``solve`` produced: per-sensor extrinsics
(``T_base_sensor``, REP-103, with their (6, 6) covariance in ``x y z roll pitch yaw`` order), the
odometry bias, observability verdicts, convergence trace, timing, provenance and the effective
config. It converts itself to the ``result.json`` layout of ``docs/formats.md`` and back, exactly;
``calibtool.report`` renders it into a run directory.

:class:`Calibration` is the plainer ``calibration.yaml`` / ``LOG.truth.yaml`` layout (values only).
"""

from __future__ import annotations

import enum
import hashlib
import importlib.metadata
import json
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml
from numpy.typing import NDArray

from calibtool import __version__
from calibtool.errors import CalibtoolError, LogError, one_line
from calibtool.geometry import (
    PARAM_NAMES_6DOF,
    T_from_xyz_quat,
    T_from_xyz_rpy,
    xyz_quat_from_T,
    xyz_rpy_from_T,
)
from calibtool.model import Extrinsic, SensorType

SCHEMA_VERSION = 1
FORMATS_DOC = "docs/formats.md"
ANGLE_PARAMS: tuple[str, ...] = ("roll", "pitch", "yaw")
DEPENDENCIES: tuple[str, ...] = (
    "rosbags",
    "mcap",
    "gtsam",
    "open3d",
    "open3d-cpu",
    "kiss-icp",
    "numpy",
    "scipy",
    "pydantic",
    "matplotlib",
    "pyyaml",
)
_HASH_CHUNK_BYTES = 1 << 20


class ResultStatus(str, enum.Enum):
    """Outcome of a solve: ``ok``; ``degenerate`` (converged, some directions not determined); ``failed``."""

    OK = "ok"
    DEGENERATE = "degenerate"
    FAILED = "failed"


class Observability(str, enum.Enum):
    """Verdict on one parameter: determined by the data, weakly so, or left at its prior."""

    OBSERVABLE = "observable"
    WEAK = "weak"
    UNOBSERVABLE = "unobservable"


# ---------------------------------------------------------------------------------------------
# Array-carrying records: immutable copies, equality that understands numpy arrays.


def deep_equal(a: Any, b: Any) -> bool:
    """Exact structural equality of records, dicts, sequences and numpy arrays (NaN equals NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        if a_arr.shape != b_arr.shape or a_arr.dtype.kind != b_arr.dtype.kind:
            return False
        return bool(np.array_equal(a_arr, b_arr, equal_nan=a_arr.dtype.kind in "fc"))
    if is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return False
        return all(deep_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    if isinstance(a, Mapping):
        return isinstance(b, Mapping) and a.keys() == b.keys() and all(deep_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(deep_equal, a, b))
    return bool(a == b)


class _Record:
    """Mixin for frozen dataclasses holding arrays: ``==`` compares contents, instances are unhashable."""

    def __eq__(self, other: object) -> bool:
        return deep_equal(self, other)

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)


def _frozen_array(value: Any, shape: tuple[int | None, ...], name: str, dtype: Any = float) -> NDArray[Any]:
    """A read-only copy of ``value`` as ``dtype``, checked against ``shape`` (None = any length)."""
    arr = np.array(value, dtype=dtype)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape, strict=True)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _rigid(value: Any, name: str) -> NDArray[np.float64]:
    """A read-only (4, 4) rigid transform, checked for finiteness and orthonormal rotation."""
    T = _frozen_array(value, (4, 4), name)
    R = T[:3, :3]
    if (
        not np.all(np.isfinite(T))
        or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])
        or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        or np.linalg.det(R) < 0
    ):
        raise ValueError(f"{name} must be a finite rigid 4x4 transform, got {T.tolist()}")
    return T


def _covariance(value: Any, n: int, name: str) -> NDArray[np.float64] | None:
    """A read-only finite (n, n) covariance with a non-negative diagonal, or None."""
    if value is None:
        return None
    cov = _frozen_array(value, (n, n), name)
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
        raise ValueError(f"{name} must be finite with a non-negative diagonal")
    return cov


def _verdicts(value: Mapping[str, Any], allowed: Sequence[str], name: str) -> dict[str, Observability]:
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise ValueError(f"{name}: unknown parameters {unknown}; expected some of {list(allowed)}")
    return {k: Observability(v) for k, v in value.items()}


# ---------------------------------------------------------------------------------------------
# The records.


@dataclass(frozen=True, eq=False)
class SensorEstimate(_Record):
    """One sensor's estimated extrinsic.

    T_base_sensor: (4, 4) maps sensor-frame points into ``parent_frame`` (metres).
    covariance: (6, 6) of ``x y z roll pitch yaw`` (m, rad; roll/pitch/yaw perturbations of the URDF
        fixed-axis angles), or None when not estimated.
    observable: verdict per parameter name (``x`` ... ``yaw``); missing names mean "not assessed".
    T_base_sensor_initial: (4, 4) the starting guess (the log's ``/tf_static`` or the config).
    """

    name: str
    frame_id: str
    parent_frame: str
    topic: str
    type: SensorType
    T_base_sensor: NDArray[np.float64]
    covariance: NDArray[np.float64] | None
    observable: dict[str, Observability]
    T_base_sensor_initial: NDArray[np.float64]

    def __post_init__(self) -> None:
        self._set("type", SensorType(self.type))
        self._set("T_base_sensor", _rigid(self.T_base_sensor, f"{self.name}.T_base_sensor"))
        self._set("T_base_sensor_initial", _rigid(self.T_base_sensor_initial, f"{self.name}.initial"))
        self._set("covariance", _covariance(self.covariance, 6, f"{self.name}.covariance"))
        self._set("observable", _verdicts(self.observable, PARAM_NAMES_6DOF, f"{self.name}.observable"))

    @property
    def translation_m(self) -> NDArray[np.float64]:
        """(3,) sensor origin in the parent frame, metres."""
        return self.T_base_sensor[:3, 3].copy()

    @property
    def rotation_rpy_rad(self) -> NDArray[np.float64]:
        """(3,) URDF roll, pitch, yaw, radians (``R = Rz(yaw) Ry(pitch) Rx(roll)``)."""
        return xyz_rpy_from_T(self.T_base_sensor)[1]

    @property
    def quaternion_xyzw(self) -> NDArray[np.float64]:
        """(4,) rotation quaternion ``[x, y, z, w]`` with ``w >= 0``."""
        return xyz_quat_from_T(self.T_base_sensor)[1]

    @property
    def vec6(self) -> NDArray[np.float64]:
        """(6,) ``x y z roll pitch yaw`` (m, rad)."""
        return np.concatenate([self.translation_m, self.rotation_rpy_rad])

    @property
    def initial_vec6(self) -> NDArray[np.float64]:
        """(6,) ``x y z roll pitch yaw`` of the starting guess (m, rad)."""
        t, rpy = xyz_rpy_from_T(self.T_base_sensor_initial)
        return np.concatenate([t, rpy])

    @property
    def sigma(self) -> dict[str, float] | None:
        """Standard deviation per parameter (``x y z`` m, ``roll pitch yaw`` rad), None without covariance."""
        return _sigma_dict(self.covariance, PARAM_NAMES_6DOF)

    def to_extrinsic(self) -> Extrinsic:
        """The shared :class:`~calibtool.model.Extrinsic` record of this estimate."""
        return Extrinsic(
            self.name, self.parent_frame, self.frame_id, self.T_base_sensor.copy(), self.covariance
        )


@dataclass(frozen=True, eq=False)
class OdometryEstimate(_Record):
    """The estimated wheel-odometry bias in one model (``twist_scale`` or ``diff_drive``, see docs).

    params: value per parameter (scales unitless, lengths in metres, names ending ``_m``).
    covariance: (P, P) in ``param_names`` order, or None. param_names: empty = the order of ``params``.
    initial_params: the starting values of the same parameters (empty when not recorded).
    """

    model: str
    params: dict[str, float]
    covariance: NDArray[np.float64] | None = None
    param_names: tuple[str, ...] = ()
    observable: dict[str, Observability] = field(default_factory=dict)
    initial_params: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(self.param_names) or tuple(self.params)
        if sorted(names) != sorted(self.params):
            raise ValueError(f"odometry param_names {list(names)} do not match params {list(self.params)}")
        self._set("param_names", names)
        self._set("params", {k: float(self.params[k]) for k in names})
        self._set("covariance", _covariance(self.covariance, len(names), "odometry.covariance"))
        self._set("observable", _verdicts(self.observable, names, "odometry.observable"))
        self._set("initial_params", _initial_params(self.initial_params, names))

    @property
    def sigma(self) -> dict[str, float] | None:
        """Standard deviation per parameter (units of the parameter), None without covariance."""
        return _sigma_dict(self.covariance, self.param_names)


@dataclass(frozen=True, eq=False)
class TrajectoryOut(_Record):
    """One trajectory of ``base_link`` in ``odom`` for one log.

    name: the log's name (file stem); label: what it is, e.g. ``optimized`` or ``wheel_odometry``.
    stamps_ns: (M,) int64 nanoseconds, non-decreasing. T_odom_base: (M, 4, 4) poses, metres.
    """

    name: str
    stamps_ns: NDArray[np.int64]
    T_odom_base: NDArray[np.float64]
    label: str

    def __post_init__(self) -> None:
        stamps = _frozen_array(self.stamps_ns, (None,), f"trajectory {self.name}.stamps_ns", np.int64)
        poses = _frozen_array(self.T_odom_base, (len(stamps), 4, 4), f"trajectory {self.name}.T_odom_base")
        if np.any(np.diff(stamps) < 0):
            raise ValueError(f"trajectory {self.name} {self.label}: stamps_ns must be non-decreasing")
        self._set("stamps_ns", stamps)
        self._set("T_odom_base", poses)


@dataclass(frozen=True, eq=False)
class ReportData(_Record):
    """Plot data for ``report.html``; not part of ``result.json``.

    residuals: per factor type, (K,) final residuals (whitened unless ``residual_units`` names a unit).
    map_before / map_after: per sensor, (N, 3) float32 map points in ``odom`` (metres), built with
        the initial and the calibrated extrinsics.
    tolerances: target sigma per parameter, looked up as ``"<sensor>.<param>"``, then ``"<param>"``,
        then ``"translation_m"`` (x y z) or ``"rotation_rad"`` (roll pitch yaw); SI units.
    """

    residuals: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    residual_units: dict[str, str] = field(default_factory=dict)
    map_before: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    map_after: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    tolerances: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._set(
            "residuals", {k: _frozen_array(v, (None,), f"residuals {k}") for k, v in self.residuals.items()}
        )
        for attr in ("map_before", "map_after"):
            clouds = getattr(self, attr)
            self._set(
                attr, {k: _frozen_array(v, (None, 3), f"{attr} {k}", np.float32) for k, v in clouds.items()}
            )
        self._set("tolerances", {k: float(v) for k, v in self.tolerances.items()})

    def tolerance(self, owner: str, param: str) -> float | None:
        """Tolerance (SI) of ``param`` of ``owner`` (a sensor name or ``odometry``), None if not given."""
        group = (
            "translation_m" if param in ("x", "y", "z") else "rotation_rad" if param in ANGLE_PARAMS else ""
        )
        for key in (f"{owner}.{param}", param, group):
            if key and key in self.tolerances:
                return self.tolerances[key]
        return None


@dataclass(frozen=True)
class ParameterValue:
    """One calibrated scalar for tables and plots: SI ``value`` and ``sigma``, ``unit`` 'm', 'rad' or ''."""

    owner: str
    name: str
    value: float
    sigma: float | None
    verdict: Observability | None
    unit: str
    initial: float | None = None

    @property
    def label(self) -> str:
        """``<owner>.<name>``, e.g. ``lidar.yaw`` or ``odometry.linear_scale``."""
        return f"{self.owner}.{self.name}"


def _initial_params(value: Mapping[str, Any], names: Sequence[str]) -> dict[str, float]:
    if value and sorted(value) != sorted(names):
        raise ValueError(f"odometry initial_params {sorted(value)} do not match params {sorted(names)}")
    return {k: float(value[k]) for k in names} if value else {}


def _sigma_dict(cov: NDArray[np.float64] | None, names: Sequence[str]) -> dict[str, float] | None:
    if cov is None:
        return None
    return {n: float(math.sqrt(v)) for n, v in zip(names, np.diag(cov), strict=True)}


def param_unit(name: str) -> str:
    """SI unit of a parameter by name: ``m`` for x y z and ``*_m``, ``rad`` for angles, ``rad/m`` for
    ``*_radpm`` (a curvature), else ``''``."""
    if name in ("x", "y", "z") or name.endswith("_m"):
        return "m"
    if name.endswith("_radpm"):
        return "rad/m"
    return "rad" if name in ANGLE_PARAMS or name.endswith("_rad") else ""


def display_value(value: float, unit: str) -> tuple[float, str]:
    """An SI value in its display unit: metres as ``mm``, radians as ``deg``, others unchanged."""
    if unit == "m":
        return value * 1e3, "mm"
    if unit == "rad":
        return math.degrees(value), "deg"
    if unit == "rad/m":
        return math.degrees(value), "deg/m"
    return value, ""


def format_quantity(value: float | None, unit: str, digits: int = 3) -> str:
    """``value`` (SI) as text in its display unit, e.g. ``12.345 mm``, ``0.500 deg``; ``-`` for None."""
    if value is None:
        return "-"
    shown, disp = display_value(value, unit)
    return f"{shown:.{digits}f} {disp}" if disp else f"{shown:.{digits + 3}f}"


@dataclass(frozen=True, eq=False)
class CalibrationResult(_Record):
    """Everything one ``solve`` produced; ``to_json_dict`` gives ``result.json`` (docs/formats.md).

    sensors: by sensor name. unobservable_directions: plain-words notes ("yaw coupled with y: ...").
    decided_by_prior: labels (``<sensor>.<param>``, ``odometry.<param>``) of the parameters their
    prior decided rather than the data (posterior sigma near the prior sigma).
    timing_s: seconds per stage. convergence: one dict per iteration (``iteration``, ``cost``,
    ``param_change``, ...). provenance: see :func:`build_provenance`. effective_config: the config as
    plain data (``model_dump(mode="json")``). trajectories and report_data are rendered into the run
    directory but are not part of ``result.json``.
    """

    status: ResultStatus
    base_frame: str
    sensors: dict[str, SensorEstimate]
    odometry: OdometryEstimate | None = None
    unobservable_directions: tuple[str, ...] = ()
    timing_s: dict[str, float] = field(default_factory=dict)
    convergence: tuple[dict[str, Any], ...] = ()
    provenance: dict[str, Any] = field(default_factory=dict)
    effective_config: dict[str, Any] = field(default_factory=dict)
    trajectories: tuple[TrajectoryOut, ...] = ()
    report_data: ReportData | None = None
    decided_by_prior: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self._set("status", ResultStatus(self.status))
        self._set("decided_by_prior", tuple(self.decided_by_prior))
        bad = [k for k, s in self.sensors.items() if k != s.name]
        if bad:
            raise ValueError(f"sensors must be keyed by their name; mismatched keys: {bad}")
        self._set("sensors", dict(self.sensors))
        self._set("unobservable_directions", tuple(self.unobservable_directions))
        self._set("timing_s", {k: float(v) for k, v in self.timing_s.items()})
        self._set("convergence", tuple(dict(c) for c in self.convergence))
        self._set("trajectories", tuple(self.trajectories))

    def parameters(self) -> list[ParameterValue]:
        """Every calibrated scalar: each sensor's ``x y z roll pitch yaw``, then the odometry params."""
        out: list[ParameterValue] = []
        for name, s in self.sensors.items():
            sigma = s.sigma or {}
            for p, v, v0 in zip(PARAM_NAMES_6DOF, s.vec6, s.initial_vec6, strict=True):
                out.append(
                    ParameterValue(
                        name, p, float(v), sigma.get(p), s.observable.get(p), param_unit(p), float(v0)
                    )
                )
        if self.odometry is not None:
            sigma = self.odometry.sigma or {}
            for p in self.odometry.param_names:
                out.append(
                    ParameterValue(
                        "odometry",
                        p,
                        self.odometry.params[p],
                        sigma.get(p),
                        self.odometry.observable.get(p),
                        param_unit(p),
                    )
                )
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """The ``result.json`` layout (plain JSON data; non-finite numbers become null)."""
        return {
            "schema_version": SCHEMA_VERSION,
            "status": self.status.value,
            "base_frame": self.base_frame,
            "sensors": {k: _sensor_to_json(s) for k, s in self.sensors.items()},
            "odometry": None if self.odometry is None else _odometry_to_json(self.odometry),
            "unobservable_directions": list(self.unobservable_directions),
            "decided_by_prior": list(self.decided_by_prior),
            "timing_s": _plain(self.timing_s),
            "convergence": _plain(list(self.convergence)),
            "provenance": _plain(self.provenance),
            "effective_config": _plain(self.effective_config),
        }

    @classmethod
    def from_json_dict(cls, data: Any, source: str = "result.json") -> CalibrationResult:
        """Read the ``result.json`` layout; raises :class:`CalibtoolError` naming the bad key."""
        doc = _Doc(source, "result.json")
        d = doc.mapping(data, "")
        version = doc.get(d, "schema_version", "")
        if version != SCHEMA_VERSION:
            doc.fail("schema_version", f"{SCHEMA_VERSION} (this calibtool's result format)", version)
        base = doc.text(doc.get(d, "base_frame", ""), "base_frame")
        status = doc.get(d, "status", "")
        if status not in {s.value for s in ResultStatus}:
            doc.fail("status", "one of ok, degenerate, failed", status)
        sensors = doc.mapping(doc.get(d, "sensors", ""), "sensors")
        odom = doc.get(d, "odometry", "", None)
        return cls(
            status=ResultStatus(status),
            base_frame=base,
            sensors={str(k): _sensor_from_json(doc, v, str(k), base) for k, v in sensors.items()},
            odometry=None if odom is None else _odometry_from_json(doc, odom),
            unobservable_directions=tuple(
                doc.text(x, "unobservable_directions[]") for x in doc.sequence(d, "unobservable_directions")
            ),
            timing_s={
                k: math.nan if v is None else doc.number(v, f"timing_s.{k}")
                for k, v in doc.mapping(d.get("timing_s", {}), "timing_s").items()
            },
            convergence=tuple(doc.mapping(c, "convergence[]") for c in doc.sequence(d, "convergence")),
            provenance=doc.mapping(d.get("provenance", {}), "provenance"),
            effective_config=doc.mapping(d.get("effective_config", {}), "effective_config"),
            decided_by_prior=tuple(
                doc.text(x, "decided_by_prior[]") for x in doc.sequence(d, "decided_by_prior")
            ),
        )

    def to_calibration(self) -> Calibration:
        """The values only, in the ``calibration.yaml`` layout."""
        odom = (
            None if self.odometry is None else OdometryParams(self.odometry.model, dict(self.odometry.params))
        )
        return Calibration(self.base_frame, {k: s.to_extrinsic() for k, s in self.sensors.items()}, odom)

    def pretty_str(self) -> str:
        """A plain-text summary: status, unobservable directions and every parameter with sigma."""
        lines = [f"status: {self.status.value} ({STATUS_WORDS[self.status]})"]
        lines += [f"  not determined: {d}" for d in self.unobservable_directions]
        lines.append(f"{'parameter':<28} {'value':>16} {'sigma':>14}  verdict")
        for p in self.parameters():
            verdict = p.verdict.value if p.verdict else "-"
            value, sigma = format_quantity(p.value, p.unit), format_quantity(p.sigma, p.unit)
            lines.append(f"{p.label:<28} {value:>16} {sigma:>14}  {verdict}")
        return "\n".join(lines)

    def write(self, out_dir: Path, *, force: bool = False) -> Path:
        """Render into a fresh run directory (see :func:`calibtool.report.write_run_dir`)."""
        from calibtool.report import write_run_dir

        return write_run_dir(self, out_dir, force=force)


STATUS_WORDS: dict[ResultStatus, str] = {
    ResultStatus.OK: "the solve converged and the data determine the calibration",
    ResultStatus.DEGENERATE: (
        "the solve converged, but the data leave some directions undetermined; those parameters stay "
        "near their initial guess"
    ),
    ResultStatus.FAILED: "the solve failed; the values are not a calibration",
}


# ---------------------------------------------------------------------------------------------
# JSON conversion.


def _plain(obj: Any) -> Any:
    """Plain JSON data from numpy values, enums, paths, tuples; non-finite floats become None."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, enum.Enum):
        return _plain(obj.value)
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _sensor_to_json(s: SensorEstimate) -> dict[str, Any]:
    t0, rpy0 = xyz_rpy_from_T(s.T_base_sensor_initial)
    return {
        "frame_id": s.frame_id,
        "parent_frame": s.parent_frame,
        "topic": s.topic,
        "type": s.type.value,
        "translation_m": _plain(s.translation_m),
        "rotation_rpy_rad": _plain(s.rotation_rpy_rad),
        "quaternion_xyzw": _plain(s.quaternion_xyzw),
        "T_base_sensor": _plain(s.T_base_sensor),
        "covariance": _plain(s.covariance),
        "sigma": s.sigma,
        "observable": _plain(s.observable),
        "initial": {
            "translation_m": _plain(t0),
            "rotation_rpy_rad": _plain(rpy0),
            "T_base_sensor": _plain(s.T_base_sensor_initial),
        },
    }


def _sensor_from_json(doc: _Doc, value: Any, name: str, base: str) -> SensorEstimate:
    where = f"sensors.{name}"
    d = doc.mapping(value, where)
    T = doc.pose(d, where)
    initial = d.get("initial")
    T0 = T if initial is None else doc.pose(doc.mapping(initial, f"{where}.initial"), f"{where}.initial")
    sensor_type = doc.get(d, "type", where)
    if sensor_type not in {t.value for t in SensorType}:
        doc.fail(f"{where}.type", "one of " + ", ".join(t.value for t in SensorType), sensor_type)
    return doc.build(
        SensorEstimate,
        where,
        name=name,
        frame_id=doc.text(doc.get(d, "frame_id", where), f"{where}.frame_id"),
        parent_frame=doc.text(d.get("parent_frame", base), f"{where}.parent_frame"),
        topic=str(d.get("topic", "")),
        type=sensor_type,
        T_base_sensor=T,
        covariance=doc.covariance(d, PARAM_NAMES_6DOF, where),
        observable=doc.mapping(d.get("observable", {}), f"{where}.observable"),
        T_base_sensor_initial=T0,
    )


def _odometry_to_json(o: OdometryEstimate) -> dict[str, Any]:
    return {
        "model": o.model,
        "params": dict(o.params),
        "sigma": o.sigma,
        "observable": _plain(o.observable),
        "param_names": list(o.param_names),
        "covariance": _plain(o.covariance),
        "initial": {"params": dict(o.initial_params)} if o.initial_params else None,
    }


def _odometry_from_json(doc: _Doc, value: Any) -> OdometryEstimate:
    d = doc.mapping(value, "odometry")
    params = doc.params(d, "odometry")
    names = tuple(doc.text(n, "odometry.param_names[]") for n in doc.sequence(d, "param_names")) or tuple(
        params
    )
    return doc.build(
        OdometryEstimate,
        "odometry",
        model=doc.text(doc.get(d, "model", "odometry"), "odometry.model"),
        params=params,
        covariance=doc.covariance(d, names, "odometry"),
        param_names=names,
        observable=doc.mapping(d.get("observable", {}), "odometry.observable"),
        initial_params={} if d.get("initial") is None else doc.params(d["initial"], "odometry.initial"),
    )


def dumps_json(data: Any) -> str:
    """Strict JSON text (no NaN/Infinity), indented, with lists of numbers kept on one line."""
    return _dumps(data, 0) + "\n"


def _dumps(obj: Any, level: int) -> str:
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, Mapping) and obj:
        items = [f"{inner}{json.dumps(str(k))}: {_dumps(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj and not all(isinstance(v, (int, float, str, type(None))) for v in obj):
        return "[\n" + ",\n".join(inner + _dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False)


def load_result(path: Path | str) -> CalibrationResult:
    """Read a ``result.json`` (or the one inside a run directory); one-line errors on bad input."""
    p = Path(path)
    if p.is_dir():
        p = p / "result.json"
    if not p.is_file():
        raise CalibtoolError(
            f"result file {p} not found; pass the result.json (or run directory) of `calibtool solve`"
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CalibtoolError(
            one_line(f"{p} is not valid JSON ({err}); pass the result.json of `calibtool solve`")
        ) from err
    return CalibrationResult.from_json_dict(data, str(p))


# ---------------------------------------------------------------------------------------------
# The calibration.yaml / LOG.truth.yaml layout.


@dataclass(frozen=True)
class OdometryParams:
    """Odometry bias values in one model: ``model`` name and ``params`` (see docs/formats.md)."""

    model: str
    params: dict[str, float]


@dataclass(frozen=True, eq=False)
class Calibration(_Record):
    """A ``calibration.yaml`` or ``LOG.truth.yaml``: sensors' ``T_base_sensor`` and odometry values.

    Truth files add ``odometry_equivalent`` (the truth in the other odometry model), ``nominal``
    (the log's ``/tf_static`` extrinsics), ``trajectory_tum`` (path relative to the file),
    ``scenario`` and ``seed``. ``source`` is the file it was read from, if any.
    """

    base_frame: str
    sensors: dict[str, Extrinsic]
    odometry: OdometryParams | None = None
    odometry_equivalent: OdometryParams | None = None
    nominal: dict[str, Extrinsic] | None = None
    trajectory_tum: str | None = None
    scenario: Any = None
    seed: int | None = None
    source: Path | None = None

    def odometry_in(self, model: str) -> OdometryParams | None:
        """The odometry values in ``model``, directly or through ``odometry.equivalent``; None if neither."""
        for o in (self.odometry, self.odometry_equivalent):
            if o is not None and o.model == model:
                return o
        return None

    def trajectory_tum_path(self) -> Path | None:
        """``trajectory_tum`` resolved against the directory of ``source``."""
        if self.trajectory_tum is None:
            return None
        base = self.source.parent if self.source is not None else Path()
        return base / self.trajectory_tum

    def to_yaml_dict(self) -> dict[str, Any]:
        """Plain data in the ``calibration.yaml`` layout (plus the truth keys that are set)."""
        out: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "base_frame": self.base_frame,
            "sensors": _sensors_yaml(self.sensors),
        }
        if self.odometry is not None:
            out["odometry"] = {"model": self.odometry.model, "params": _plain(self.odometry.params)}
            if self.odometry_equivalent is not None:
                eq = self.odometry_equivalent
                out["odometry"]["equivalent"] = {"model": eq.model, "params": _plain(eq.params)}
        if self.nominal is not None:
            out["nominal"] = _sensors_yaml(self.nominal)
        if self.trajectory_tum is not None:
            out["trajectory_tum"] = self.trajectory_tum
        if self.scenario is not None:
            out["scenario"] = _plain(self.scenario)
        if self.seed is not None:
            out["seed"] = int(self.seed)
        return out


def _sensors_yaml(sensors: Mapping[str, Extrinsic]) -> dict[str, Any]:
    out = {}
    for name, e in sensors.items():
        t, rpy = xyz_rpy_from_T(e.T_base_sensor)
        out[name] = {
            "frame_id": e.frame_id,
            "parent_frame": e.parent_frame,
            "translation_m": _plain(t),
            "rotation_rpy_rad": _plain(rpy),
            "quaternion_xyzw": _plain(xyz_quat_from_T(e.T_base_sensor)[1]),
        }
    return out


def dumps_yaml(data: Any) -> str:
    """YAML text of plain data, keys in insertion order, floats written to round-trip exactly."""
    return yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=110)


def calibration_from_dict(data: Any, source: str = "calibration.yaml") -> Calibration:
    """Read the ``calibration.yaml`` / ``LOG.truth.yaml`` layout; :class:`CalibtoolError` on bad data."""
    doc = _Doc(source, "calibration.yaml / LOG.truth.yaml")
    d = doc.mapping(data, "")
    version = d.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        doc.fail("schema_version", str(SCHEMA_VERSION), version)
    base = doc.text(d.get("base_frame", "base_link"), "base_frame")
    odom = d.get("odometry")
    odometry = equivalent = None
    if odom is not None:
        odometry = _odometry_params(doc, odom, "odometry")
        eq = doc.mapping(odom, "odometry").get("equivalent")
        equivalent = None if eq is None else _odometry_params(doc, eq, "odometry.equivalent")
    nominal = d.get("nominal")
    traj = d.get("trajectory_tum")
    seed = d.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        doc.fail("seed", "an integer", seed)
    return Calibration(
        base_frame=base,
        sensors=_sensors_from_yaml(doc, doc.get(d, "sensors", ""), "sensors", base),
        odometry=odometry,
        odometry_equivalent=equivalent,
        nominal=None if nominal is None else _sensors_from_yaml(doc, nominal, "nominal", base),
        trajectory_tum=None if traj is None else doc.text(traj, "trajectory_tum"),
        scenario=d.get("scenario"),
        seed=seed,
        source=Path(source),
    )


def _sensors_from_yaml(doc: _Doc, value: Any, where: str, base: str) -> dict[str, Extrinsic]:
    out = {}
    for name, entry in doc.mapping(value, where).items():
        w = f"{where}.{name}"
        e = doc.mapping(entry, w)
        out[str(name)] = Extrinsic(
            sensor=str(name),
            parent_frame=doc.text(e.get("parent_frame", base), f"{w}.parent_frame"),
            frame_id=doc.text(doc.get(e, "frame_id", w), f"{w}.frame_id"),
            T_base_sensor=doc.pose(e, w),
        )
    return out


def _odometry_params(doc: _Doc, value: Any, where: str) -> OdometryParams:
    d = doc.mapping(value, where)
    return OdometryParams(doc.text(doc.get(d, "model", where), f"{where}.model"), doc.params(d, where))


def load_calibration(path: Path | str) -> Calibration:
    """Read a ``calibration.yaml`` or ``LOG.truth.yaml``; one-line :class:`CalibtoolError` on bad input."""
    p = Path(path)
    if not p.is_file():
        raise CalibtoolError(
            f"calibration file {p} not found; pass a calibration.yaml (from `calibtool solve`) "
            "or a LOG.truth.yaml"
        )
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise CalibtoolError(
            one_line(f"{p} is not valid YAML ({err}); pass a calibration.yaml or LOG.truth.yaml")
        ) from err
    return calibration_from_dict(data, str(p))


# ---------------------------------------------------------------------------------------------
# Checked reading of plain data, with one-line errors naming the file and the key.

_MISSING: Any = object()


def _describe(value: Any) -> str:
    if value is _MISSING:
        return "nothing"
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


class _Doc:
    """Accessors over plain data read from one file; every failure raises a one-line CalibtoolError."""

    def __init__(self, source: str, layout: str) -> None:
        self.source = source
        self.layout = layout

    def fail(self, where: str, expected: str, found: Any) -> NoReturn:
        raise CalibtoolError(
            one_line(
                f"{self.source}: '{where or '<top level>'}' must be {expected}, found {_describe(found)}; "
                f"write the {self.layout} layout of {FORMATS_DOC}"
            )
        )

    def get(self, d: Mapping[str, Any], key: str, where: str, default: Any = _MISSING) -> Any:
        if key in d:
            return d[key]
        if default is not _MISSING:
            return default
        self.fail(f"{where}.{key}" if where else key, "present", _MISSING)

    def mapping(self, value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(where, "a mapping", value)
        return dict(value)

    def sequence(self, d: Mapping[str, Any], key: str) -> list[Any]:
        value = d.get(key, [])
        if not isinstance(value, list):
            self.fail(key, "a list", value)
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, "a non-empty string", value)
        return value

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(where, "a finite number", value)
        return float(value)

    def array(self, value: Any, shape: tuple[int, ...], where: str) -> NDArray[np.float64]:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
            self.fail(where, f"{'x'.join(map(str, shape))} finite numbers", value)
        return arr

    def params(self, d: Mapping[str, Any], where: str) -> dict[str, float]:
        params = self.mapping(self.get(d, "params", where), f"{where}.params")
        return {str(k): self.number(v, f"{where}.params.{k}") for k, v in params.items()}

    def pose(self, d: Mapping[str, Any], where: str) -> NDArray[np.float64]:
        """``T_base_sensor`` if given, else translation with quaternion or rpy (both: must agree)."""
        # The 4x4 matrix (result.json) is exact; rpy and quaternion are derived, rounded views of it.
        if "T_base_sensor" in d:
            return self.array(d["T_base_sensor"], (4, 4), f"{where}.T_base_sensor")
        t = self.array(self.get(d, "translation_m", where), (3,), f"{where}.translation_m")
        rpy = d.get("rotation_rpy_rad")
        quat = d.get("quaternion_xyzw")
        if quat is None:
            if rpy is None:
                self.fail(f"{where}.rotation_rpy_rad", "present (or quaternion_xyzw)", _MISSING)
            return T_from_xyz_rpy(t, self.array(rpy, (3,), f"{where}.rotation_rpy_rad"))
        q = self.array(quat, (4,), f"{where}.quaternion_xyzw")
        if not 0.5 < np.linalg.norm(q) < 2.0:
            self.fail(f"{where}.quaternion_xyzw", "a unit quaternion [x, y, z, w]", quat)
        T = T_from_xyz_quat(t, q)
        if rpy is not None:
            R_rpy = T_from_xyz_rpy(t, self.array(rpy, (3,), f"{where}.rotation_rpy_rad"))[:3, :3]
            if not np.allclose(R_rpy, T[:3, :3], atol=1e-6):
                self.fail(f"{where}.rotation_rpy_rad", "the rotation of quaternion_xyzw (or removed)", rpy)
        return T

    def covariance(
        self, d: Mapping[str, Any], names: Sequence[str], where: str
    ) -> NDArray[np.float64] | None:
        """``covariance`` (n, n), else a diagonal one from ``sigma``, else None."""
        n = len(names)
        if d.get("covariance") is not None:
            return self.array(d["covariance"], (n, n), f"{where}.covariance")
        sigma = d.get("sigma")
        if sigma is None:
            return None
        s = self.mapping(sigma, f"{where}.sigma")
        return np.diag(
            [self.number(self.get(s, k, f"{where}.sigma"), f"{where}.sigma.{k}") ** 2 for k in names]
        )

    def build(self, cls: Any, where: str, **kwargs: Any) -> Any:
        try:
            return cls(**kwargs)
        except ValueError as err:
            raise CalibtoolError(one_line(f"{self.source}: '{where}' is invalid: {err}")) from err


# ---------------------------------------------------------------------------------------------
# Provenance.


def build_provenance(
    inputs: Sequence[Path | str],
    seed: int | None,
    command: str | Sequence[str],
    extra_versions: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Provenance of a run: tool and dependency versions, inputs with sizes and sha256, seed, command.

    A directory input (a rosbag2 folder) is listed file by file. ``command`` may be the argv list.
    ``extra_versions`` adds or overrides dependency versions. Raises :class:`LogError` for a missing input.
    """
    import shlex

    deps = dependency_versions()
    deps.update(extra_versions or {})
    records = [rec for p in inputs for rec in _input_records(Path(p))]
    return {
        "calibtool": __version__,
        "dependencies": deps,
        "inputs": records,
        "seed": seed,
        "command": command if isinstance(command, str) else shlex.join(command),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def dependency_versions() -> dict[str, str | None]:
    """Installed version of each dependency (None if absent; only the installed open3d variant)."""
    out: dict[str, str | None] = {}
    for name in DEPENDENCIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            if not name.startswith("open3d"):
                out[name] = None
    if "open3d" not in out and "open3d-cpu" not in out:
        out["open3d"] = None
    return out


def _input_records(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        raise LogError(f"input {path} not found; provenance needs every input log to exist")
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return [
        {"path": str(f.resolve()), "size_bytes": f.stat().st_size, "sha256": sha256_file(f)} for f in files
    ]


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    try:
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(_HASH_CHUNK_BYTES), b""):
                h.update(chunk)
    except OSError as err:
        raise LogError(one_line(f"cannot read input {path} for its hash: {err}")) from err
    return h.hexdigest()


__all__ = [
    "SCHEMA_VERSION",
    "Calibration",
    "CalibrationResult",
    "Observability",
    "OdometryEstimate",
    "OdometryParams",
    "ParameterValue",
    "ReportData",
    "ResultStatus",
    "SensorEstimate",
    "TrajectoryOut",
    "build_provenance",
    "calibration_from_dict",
    "deep_equal",
    "dumps_json",
    "dumps_yaml",
    "format_quantity",
    "load_calibration",
    "load_result",
]
