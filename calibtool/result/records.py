"""The result records: what one ``solve`` produced, and the plainer calibration values.

:class:`CalibrationResult` carries per-sensor extrinsics (``T_base_sensor``, REP-103, with their
(6, 6) covariance in ``x y z roll pitch yaw`` order), the odometry bias, observability verdicts,
convergence trace, timing, provenance and the effective config. :class:`Calibration` holds the
values of a ``calibration.yaml`` / ``LOG.truth.yaml``. The records neither read, write nor render
themselves: ``json_io`` and ``yaml_layouts`` convert them, ``calibtool.report`` renders them.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.geometry import PARAM_NAMES_6DOF, xyz_quat_from_T, xyz_rpy_from_T
from calibtool.model import Extrinsic, SensorType

ANGLE_PARAMS: tuple[str, ...] = ("roll", "pitch", "yaw")
TIME_OFFSET = "time_offset_s"
SENSOR_PARAM_NAMES: tuple[str, ...] = (*PARAM_NAMES_6DOF, TIME_OFFSET)
"""A sensor's parameters in covariance order: the pose, then its clock offset (seconds)."""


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
    NOT_ESTIMATED = "not_estimated"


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
    """One sensor's estimated extrinsic, as reported (``pipeline.solve`` builds it from the solver's
    ``SensorSolution`` and the sensor's setup).

    T_base_sensor: (4, 4) maps sensor-frame points into ``parent_frame`` (metres).
    covariance: (7, 7) of ``x y z roll pitch yaw time_offset_s`` (m, rad, s; roll/pitch/yaw
        perturbations of the URDF fixed-axis angles), (6, 6) without the clock offset (results of
        older versions), or None when not estimated.
    observable: verdict per parameter name (``x`` ... ``yaw``, ``time_offset_s``); missing names
        mean "not assessed".
    T_base_sensor_initial: (4, 4) the starting guess (the log's ``/tf_static`` or the config).
    time_offset_s / time_offset_initial_s: the clock offset (the sensor saw the world at odometry
        time ``stamp + time_offset_s``) and its start, seconds.
    not_estimated: per parameter held at its start (verdict ``not_estimated``), why: e.g. a 2D
        laser's ``z``, ``roll``, ``pitch`` ("a horizontal 2D scan sees no height or tilt").
    mount_joint: (parent, child) of the joint the URDF and launch outputs write for this sensor, ""
        for ``(parent_frame, frame_id)``: the editable joint of a chain several links below the
        base (``base_link -> base_laser`` for ``base_link -> base_laser -> neato_laser``), or a new
        frame for a sensor its driver stamps in the base frame itself (``base_link -> laser_link``).
        T_mountparent_base / T_mountchild_sensor: (4, 4) the fixed transforms from the joint's
        parent to the base and from its child to ``frame_id`` (see :attr:`T_joint`).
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
    time_offset_s: float = 0.0
    time_offset_initial_s: float = 0.0
    not_estimated: dict[str, str] = field(default_factory=dict)
    mount_joint: tuple[str, str] = ("", "")
    T_mountparent_base: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    T_mountchild_sensor: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        self._set("type", SensorType(self.type))
        joint = tuple(str(f) for f in self.mount_joint)
        if len(joint) != 2 or (joint[0] == "") != (joint[1] == ""):
            raise ValueError(f"{self.name}.mount_joint must be (parent, child) or ('', ''), got {joint}")
        if joint[0] and joint[0] == joint[1]:
            raise ValueError(f"{self.name}.mount_joint joins {joint[0]} to itself")
        if joint == (self.parent_frame, self.frame_id):
            joint = ("", "")  # the sensor's own joint, written as such
        self._set("mount_joint", joint)
        self._set("T_mountparent_base", _rigid(self.T_mountparent_base, f"{self.name}.T_mountparent_base"))
        self._set("T_mountchild_sensor", _rigid(self.T_mountchild_sensor, f"{self.name}.T_mountchild_sensor"))
        unknown = sorted(set(self.not_estimated) - set(SENSOR_PARAM_NAMES))
        if unknown:
            raise ValueError(
                f"{self.name}.not_estimated: unknown parameters {unknown}; expected some of "
                f"{list(SENSOR_PARAM_NAMES)}"
            )
        self._set("not_estimated", {str(k): str(v) for k, v in self.not_estimated.items()})
        self._set("T_base_sensor", _rigid(self.T_base_sensor, f"{self.name}.T_base_sensor"))
        self._set("T_base_sensor_initial", _rigid(self.T_base_sensor_initial, f"{self.name}.initial"))
        n = 6 if self.covariance is not None and np.shape(self.covariance) == (6, 6) else 7
        self._set("covariance", _covariance(self.covariance, n, f"{self.name}.covariance"))
        self._set("observable", _verdicts(self.observable, SENSOR_PARAM_NAMES, f"{self.name}.observable"))
        for attr in ("time_offset_s", "time_offset_initial_s"):
            value = float(getattr(self, attr))
            if not math.isfinite(value):
                raise ValueError(f"{self.name}.{attr} must be finite, got {value}")
            self._set(attr, value)

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameters in covariance order: ``x y z roll pitch yaw`` and, when estimated,
        ``time_offset_s``."""
        if self.covariance is not None and len(self.covariance) == 6:
            return PARAM_NAMES_6DOF
        return SENSOR_PARAM_NAMES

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
        """Standard deviation per parameter (``x y z`` m, ``roll pitch yaw`` rad, ``time_offset_s``
        s), None without covariance."""
        return _sigma_dict(self.covariance, self.param_names)

    @property
    def joint(self) -> tuple[str, str]:
        """(parent, child) of the joint the URDF and launch outputs write (see ``mount_joint``)."""
        return self.mount_joint if self.mount_joint[0] else (self.parent_frame, self.frame_id)

    @property
    def T_joint(self) -> NDArray[np.float64]:
        """(4, 4) that joint's origin, child in parent: ``T_mountparent_base @ T_base_sensor @
        inv(T_mountchild_sensor)``; ``T_base_sensor`` when the joint is the sensor's own."""
        return self.T_mountparent_base @ self.T_base_sensor @ np.linalg.inv(self.T_mountchild_sensor)

    @property
    def joint_note(self) -> str | None:
        """One line on why the written joint is not ``parent_frame -> frame_id``; None when it is."""
        parent, child = self.joint
        if (parent, child) == (self.parent_frame, self.frame_id):
            return None
        if self.frame_id == self.parent_frame:
            return (
                f"the driver stamps {self.topic or self.name} in the base frame {self.frame_id} itself; the "
                f"outputs name the sensor's frame {child} (joint {parent} -> {child}): set the driver's "
                f"frame_id to {child}"
            )
        rest = "" if child == self.frame_id else f"; {child} -> {self.frame_id} stays as recorded"
        return (
            f"{self.frame_id} hangs below {self.parent_frame} through {parent} -> {child}, the joint to "
            f"edit: its origin here moves the sensor by the calibration{rest}"
        )

    def to_extrinsic(self) -> Extrinsic:
        """The shared :class:`~calibtool.model.Extrinsic` record of this estimate."""
        cov = None if self.covariance is None else self.covariance[:6, :6].copy()
        return Extrinsic(
            self.name, self.parent_frame, self.frame_id, self.T_base_sensor.copy(), cov, self.time_offset_s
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
    map_times_s: per sensor, (N,) float32 seconds from its log's first wheel-odometry stamp to the
        keyframe each map point came from, in the order of ``map_before`` / ``map_after`` (which
        then hold the same keyframes); empty when not recorded.
    tolerances: target sigma per parameter, looked up as ``"<sensor>.<param>"``, then ``"<param>"``,
        then ``"translation_m"`` (x y z) or ``"rotation_rad"`` (roll pitch yaw); SI units.
    """

    residuals: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    residual_units: dict[str, str] = field(default_factory=dict)
    map_before: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    map_after: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    tolerances: dict[str, float] = field(default_factory=dict)
    map_times_s: dict[str, NDArray[np.float32]] = field(default_factory=dict)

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
        times = {
            k: _frozen_array(v, (None,), f"map_times_s {k}", np.float32) for k, v in self.map_times_s.items()
        }
        for k, t in times.items():
            for attr in ("map_before", "map_after"):
                clouds = getattr(self, attr)
                if k in clouds and len(clouds[k]) != len(t):
                    raise ValueError(
                        f"map_times_s {k} has {len(t)} times for the {len(clouds[k])} points of {attr} {k}"
                    )
        self._set("map_times_s", times)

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
    reason: str = ""
    """Why the parameter was not estimated (verdict ``not_estimated``), else empty."""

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
    if name.endswith("_s"):
        return "s"
    return "rad" if name in ANGLE_PARAMS or name.endswith("_rad") else ""


@dataclass(frozen=True)
class FloorInfo:
    """Where the z values are measured from: the floor's height ``z_base_m`` in the base frame
    (m), where that came from (``source``: 'tf', 'config' or 'assumed') and a sentence saying so."""

    z_base_m: float
    source: str
    statement: str


@dataclass(frozen=True, eq=False)
class MapConsistency(_Record):
    """One sensor's scan-to-map residual (metres): each keyframe's map points against the nearest
    map point of its other keyframes, through the initial extrinsics on the wheel odometry
    (``before``) and the calibrated ones on the optimized trajectory (``after``); median and 90th
    percentile over ``n_points`` points (NaN when there are none). What counts:
    ``calibtool.report.map_consistency``."""

    before_median_m: float
    after_median_m: float
    before_p90_m: float
    after_p90_m: float
    n_points: int

    def __post_init__(self) -> None:
        for f in ("before_median_m", "after_median_m", "before_p90_m", "after_p90_m"):
            self._set(f, float(getattr(self, f)))
        if int(self.n_points) != self.n_points or self.n_points < 0:
            raise ValueError(f"map consistency n_points must be a count >= 0, found {self.n_points}")
        self._set("n_points", int(self.n_points))


@dataclass(frozen=True, eq=False)
class CalibrationResult(_Record):
    """Everything one ``solve`` produced; ``json_io.result_to_json_dict`` gives ``result.json``.

    sensors: by sensor name. unobservable_directions: the directions the data leave undetermined, in
    words ("yaw coupled with y: ..."). notes: the solver's message and what the front end did
    (measured again, clouds left out, data lost in a damaged log).
    decided_by_prior: labels (``<sensor>.<param>``, ``odometry.<param>``) of the parameters their
    prior decided rather than the data (posterior sigma near the prior sigma).
    timing_s: seconds per stage. convergence: one dict per iteration (``iteration``, ``cost``,
    ``param_change``, ...). provenance: see :func:`build_provenance`. effective_config: the config as
    plain data (``model_dump(mode="json")``). trajectories and report_data are rendered into the run
    directory but are not part of ``result.json``. floor: where the z values are measured from.
    data_sigma: per parameter label, the sigma the data alone give it (priors, floor and first-pose
    anchors removed; inf where the data say nothing). rejections: per sensor, how many of its
    measurements were left out or down-weighted, by reason. map_consistency: per sensor, the
    scan-to-map residual before and after calibration (evidence without truth that the map improved).
    """

    status: ResultStatus
    base_frame: str
    sensors: dict[str, SensorEstimate]
    odometry: OdometryEstimate | None = None
    unobservable_directions: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    timing_s: dict[str, float] = field(default_factory=dict)
    convergence: tuple[dict[str, Any], ...] = ()
    provenance: dict[str, Any] = field(default_factory=dict)
    effective_config: dict[str, Any] = field(default_factory=dict)
    trajectories: tuple[TrajectoryOut, ...] = ()
    report_data: ReportData | None = None
    decided_by_prior: tuple[str, ...] = ()
    floor: FloorInfo | None = None
    data_sigma: dict[str, float] = field(default_factory=dict)
    rejections: dict[str, dict[str, int]] = field(default_factory=dict)
    map_consistency: dict[str, MapConsistency] = field(default_factory=dict)
    belief_npz: bytes | None = None
    """``belief.npz`` for ``plan-next`` (``calibtool.planning.belief``); not part of result.json."""

    def __post_init__(self) -> None:
        self._set("status", ResultStatus(self.status))
        self._set("decided_by_prior", tuple(self.decided_by_prior))
        bad = [k for k, s in self.sensors.items() if k != s.name]
        if bad:
            raise ValueError(f"sensors must be keyed by their name; mismatched keys: {bad}")
        self._set("sensors", dict(self.sensors))
        self._set("unobservable_directions", tuple(self.unobservable_directions))
        self._set("notes", tuple(self.notes))
        self._set("timing_s", {k: float(v) for k, v in self.timing_s.items()})
        self._set("convergence", tuple(dict(c) for c in self.convergence))
        self._set("trajectories", tuple(self.trajectories))
        self._set("data_sigma", {k: float(v) for k, v in self.data_sigma.items()})
        self._set("rejections", {k: {r: int(n) for r, n in v.items()} for k, v in self.rejections.items()})
        self._set("map_consistency", dict(self.map_consistency))

    def parameters(self) -> list[ParameterValue]:
        """Every calibrated scalar: each sensor's ``x y z roll pitch yaw``, then the odometry params."""
        out: list[ParameterValue] = []
        for name, s in self.sensors.items():
            sigma = s.sigma or {}
            values = list(zip(PARAM_NAMES_6DOF, s.vec6, s.initial_vec6, strict=True))
            if TIME_OFFSET in s.param_names:
                values.append((TIME_OFFSET, s.time_offset_s, s.time_offset_initial_s))
            for p, v, v0 in values:
                out.append(
                    ParameterValue(
                        name,
                        p,
                        float(v),
                        sigma.get(p),
                        s.observable.get(p),
                        param_unit(p),
                        float(v0),
                        s.not_estimated.get(p, ""),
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

    def to_calibration(self) -> Calibration:
        """The values only, in the ``calibration.yaml`` layout."""
        odom = (
            None if self.odometry is None else OdometryParams(self.odometry.model, dict(self.odometry.params))
        )
        return Calibration(self.base_frame, {k: s.to_extrinsic() for k, s in self.sensors.items()}, odom)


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
