"""The belief a solve leaves in its run directory for ``plan-next`` (``belief.npz``, numpy only).

Everything the planner needs without running the front end again (``docs/formats.md``):

- the calibration estimate and the joint Gaussian over the calibration (every sensor's extrinsic
  and clock offset, the odometry bias), each log's last keyframe pose and its plane landmarks, in
  GTSAM's tangent coordinates at the solution (``calibtool.solver.belief``), with the priors'
  information on the calibration apart (data-only = posterior - priors);
- per log: the last pose in its odom frame, the plane landmarks with their extents (sample points
  on the part of each plane that was seen, and which sensor saw each one), the plane observations
  the solve used (from where, how many inliers, how rough: the planner's measurement model is
  calibrated on them) and a 2D occupancy grid of the mapped area;
- per sensor: its type, cloud rate and the field of view and ranges its clouds covered.

The file is an ``.npz`` of plain arrays (no pickles) with a JSON ``meta`` entry; ``schema_version``
says which layout it is.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import PlanningError

SCHEMA_VERSION = 1
BELIEF_FILE = "belief.npz"
DIRECTION_BIN_RAD = np.deg2rad(5.0)
SHORT_RANGE_M = 10.0
"""Sensors whose 99th-percentile range (``SensorModel.range_m``) is below this are the short-range
ones (depth cameras): transits serve them, and they are predicted on a grid of samples of their own."""
N_AZIMUTH_BINS = 72
N_ELEVATION_BINS = 36


def direction_bins(points_xyz: NDArray[np.floating]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(elevation, azimuth) bin indices of each point's direction from the origin (see SensorModel)."""
    P = np.asarray(points_xyz, float).reshape(-1, 3)
    az = np.arctan2(P[:, 1], P[:, 0])
    el = np.arctan2(P[:, 2], np.hypot(P[:, 0], P[:, 1]))
    a = np.clip(((az + np.pi) / DIRECTION_BIN_RAD).astype(np.intp), 0, N_AZIMUTH_BINS - 1)
    e = np.clip(((el + np.pi / 2) / DIRECTION_BIN_RAD).astype(np.intp), 0, N_ELEVATION_BINS - 1)
    return e, a


def view_cone(direction_mask: NDArray[np.bool_]) -> tuple[NDArray[np.float64], float]:
    """A cone (unit axis (3,), cosine of its half angle) holding every direction of the bins set in
    ``direction_mask`` (see :class:`SensorModel`), with a bin's diagonal to spare; a half angle
    of 180 degrees (cosine -1) when the bins spread over more than a hemisphere."""
    e, a = np.nonzero(np.asarray(direction_mask, bool))
    if not len(e):
        return np.array([1.0, 0.0, 0.0]), -1.0
    el_lo, az_lo = e * DIRECTION_BIN_RAD - np.pi / 2, a * DIRECTION_BIN_RAD - np.pi
    corners = [(el_lo + i * DIRECTION_BIN_RAD, az_lo + j * DIRECTION_BIN_RAD) for i in (0, 1) for j in (0, 1)]
    el = np.concatenate([c[0] for c in corners])
    az = np.concatenate([c[1] for c in corners])
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    axis = u.mean(axis=0)
    if np.linalg.norm(axis) < 1e-6:
        return np.array([1.0, 0.0, 0.0]), -1.0
    axis /= np.linalg.norm(axis)
    half = float(np.arccos(np.clip(u @ axis, -1.0, 1.0)).max()) + np.sqrt(2.0) * DIRECTION_BIN_RAD
    return axis, (float(np.cos(half)) if half < np.pi / 2 else -1.0)


def bin_directions(direction_mask: NDArray[np.bool_], per_side: int = 1) -> NDArray[np.float64]:
    """(N, 3) unit directions in the bins set in ``direction_mask``: ``per_side``^2 of each, on a
    grid inside it (1: its centre)."""
    e, a = np.nonzero(np.asarray(direction_mask, bool))
    f = (np.arange(per_side) + 0.5) / per_side
    fe, fa = (g.ravel() for g in np.meshgrid(f, f, indexing="ij"))
    el = ((e[:, None] + fe[None, :]) * DIRECTION_BIN_RAD - np.pi / 2).ravel()
    az = ((a[:, None] + fa[None, :]) * DIRECTION_BIN_RAD - np.pi).ravel()
    return np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def mirrored_fov(direction_mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """A depth camera's field of view from the directions it returned points in: those directions
    mirrored about its optical axis (the coordinate axis, of x, y, z either way, nearest their mean:
    +z in an optical frame, +x in a body frame), left-right and up-down, added to the mask.

    A pinhole camera's view is symmetric about its axis, but it returns points only where a
    surface lies within its range: in a large hall a camera tilted down returns the floor and
    nothing above it. Its mask alone would say it can never see a wall, from anywhere; mirrored,
    the upper half of the view is there for a wall it is driven up to. Where the whole view
    returned points (a room), mirroring adds nothing."""
    mask = np.asarray(direction_mask, bool)
    u = bin_directions(mask, per_side=3)  # bins shrink towards the poles: sample each densely
    if not len(u):
        return mask
    mean = u.mean(axis=0)
    k = int(np.argmax(np.abs(mean)))
    others = [i for i in range(3) if i != k]
    out = mask.copy()
    for flip in ((-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)):
        v = u.copy()
        v[:, others[0]] *= flip[0]
        v[:, others[1]] *= flip[1]
        e, a = direction_bins(v)
        out[e, a] = True
    return out


@dataclass(frozen=True, eq=False)
class SensorModel:
    """What a sensor's clouds covered, in its own frame (any convention: a camera's optical frame
    works as well as a LiDAR's x-forward one).

    direction_mask: (E, A) bool over elevation ``[-pi/2, pi/2]`` and azimuth ``[-pi, pi)`` bins of
    :data:`DIRECTION_BIN_RAD` (azimuth ``atan2(y, x)``, elevation ``atan2(z, hypot(x, y))``): the
    directions in which the sensor returned points. range_m: (lo, hi), 1st / 99th percentile.
    """

    name: str
    type: str
    rate_hz: float
    direction_mask: NDArray[np.bool_]
    range_m: tuple[float, float]
    motion_weight: float
    """Share of this sensor's possible motion factors the solve kept (gates, robust weights)."""
    plane_weight: float = 1.0
    """Mean robust-kernel weight of its plane factors at the solution (the share of their
    information a solve keeps: residuals are never zero)."""

    @cached_property
    def view_mask(self) -> NDArray[np.bool_]:
        """The directions a prediction lets the sensor see: a depth camera's :func:`mirrored_fov`,
        any other sensor's :attr:`direction_mask` as it is (a LiDAR's sweep is not symmetric)."""
        if self.type == "rgbd":
            return mirrored_fov(self.direction_mask)
        return np.asarray(self.direction_mask, bool)

    @cached_property
    def cone(self) -> tuple[NDArray[np.float64], float]:
        """:func:`view_cone` of :attr:`view_mask`: no direction outside it is in the mask."""
        return view_cone(self.view_mask)


@dataclass(frozen=True, eq=False)
class Grid:
    """Occupancy grid in a log's odom frame: cells (H, W) int8, -1 unknown, 0 free, 1 occupied;
    cell (r, c) covers ``origin_xy_m + [c, r] * resolution_m`` to one cell further. top_z_m (H, W)
    float32: each occupied cell's top, as :class:`calibtool.planning.grid.OccupancyGrid` defines
    it (NaN elsewhere); None when the file has none (an occupied cell is then of any height)."""

    origin_xy_m: NDArray[np.float64]
    resolution_m: float
    cells: NDArray[np.int8]
    top_z_m: NDArray[np.float32] | None = None


@dataclass(frozen=True, eq=False)
class LogBelief:
    """One log: its last pose, its planes and what saw them, its occupancy grid.

    landmark_ids (L,), landmark_coeffs (L, 4) in odom, landmark_is_floor (L,).
    extent_xyz (P, 3) float32 sample points of the seen parts, extent_landmark (P,) their landmark
    id, extent_sensors (P,) bit mask of the sensors (in ``Belief.sensors`` order) that saw them.
    obs_*: one row per plane observation used: sensor index, landmark id, T_odom_sensor (K, 4, 4)
    at the keyframe, inlier count and RMS (m).
    path_xy_m (M, 2): the keyframe positions driven.
    """

    name: str
    T_odom_last: NDArray[np.float64]
    last_stamp_ns: int
    landmark_ids: NDArray[np.int64]
    landmark_coeffs: NDArray[np.float64]
    landmark_is_floor: NDArray[np.bool_]
    extent_xyz: NDArray[np.float32]
    extent_landmark: NDArray[np.int64]
    extent_sensors: NDArray[np.int64]
    obs_sensor: NDArray[np.int64]
    obs_landmark: NDArray[np.int64]
    obs_T_odom_sensor: NDArray[np.float64]
    obs_n_inliers: NDArray[np.int64]
    obs_rms_m: NDArray[np.float64]
    path_xy_m: NDArray[np.float64]
    grid: Grid


@dataclass(frozen=True, eq=False)
class Belief:
    """The belief of one solve; see the module docstring.

    param_labels / tolerances / estimated / values_user / sigma_user: the calibration parameters
    in result.json's order (``<sensor>.<param>``, ``odometry.<param>``; SI units).
    blocks, covariance, information, prior_information, user_from_tangent: as
    ``calibtool.solver.belief.JointBelief``.
    """

    status: str
    param_labels: tuple[str, ...]
    tolerances: NDArray[np.float64]
    estimated: NDArray[np.bool_]
    values_user: NDArray[np.float64]
    sigma_user: NDArray[np.float64]
    blocks: tuple[tuple[str, str, int], ...]
    covariance: NDArray[np.float64]
    information: NDArray[np.float64]
    prior_information: NDArray[np.float64]
    user_from_tangent: NDArray[np.float64]
    T_base_sensor: dict[str, NDArray[np.float64]]
    time_offset_s: dict[str, float]
    odometry_model: str
    odometry_params: tuple[str, ...]
    omega: NDArray[np.float64]
    odometry_rate_hz: float
    floor_height_m: float
    odometry_weight: float
    sensors: tuple[SensorModel, ...]
    logs: tuple[LogBelief, ...]
    extra: dict[str, Any] = field(default_factory=dict)
    noise_scale: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """How many times the solve widened each measurement group's noise models to its residuals
    (``SolveOutput.noise_scale``); a predicted measurement is widened the same."""

    @property
    def n_calib(self) -> int:
        """Number of calibration tangent coordinates (the first rows of the joint matrices)."""
        return sum(d for k, _, d in self.blocks if k in ("extrinsic", "time_offset", "bias"))

    def calib_information(self) -> NDArray[np.float64]:
        """(C, C) posterior information of the calibration alone (tangent), the others marginalized."""
        c = self.n_calib
        cov = self.covariance[:c, :c]
        return np.asarray(np.linalg.inv(0.5 * (cov + cov.T)))

    def sensor_index(self, name: str) -> int:
        """Position of sensor ``name`` in :attr:`sensors`."""
        return next(i for i, s in enumerate(self.sensors) if s.name == name)


# ------------------------------------------------------------------------------------------ file I/O
_LOG_ARRAYS = (
    "T_odom_last",
    "landmark_ids",
    "landmark_coeffs",
    "landmark_is_floor",
    "extent_xyz",
    "extent_landmark",
    "extent_sensors",
    "obs_sensor",
    "obs_landmark",
    "obs_T_odom_sensor",
    "obs_n_inliers",
    "obs_rms_m",
    "path_xy_m",
)


def belief_bytes(b: Belief) -> bytes:
    """The ``belief.npz`` content of ``b``."""
    arrays: dict[str, NDArray[Any]] = {
        "tolerances": b.tolerances,
        "estimated": b.estimated,
        "values_user": b.values_user,
        "sigma_user": b.sigma_user,
        "covariance": b.covariance,
        "information": b.information,
        "prior_information": b.prior_information,
        "user_from_tangent": b.user_from_tangent,
        "omega": b.omega,
    }
    for s in b.sensors:
        arrays[f"sensor/{s.name}/T_base_sensor"] = b.T_base_sensor[s.name]
        arrays[f"sensor/{s.name}/direction_mask"] = s.direction_mask
    for k, lg in enumerate(b.logs):
        for name in _LOG_ARRAYS:
            arrays[f"log{k}/{name}"] = np.asarray(getattr(lg, name))
        arrays[f"log{k}/grid_cells"] = lg.grid.cells
        arrays[f"log{k}/grid_origin_xy_m"] = lg.grid.origin_xy_m
        if lg.grid.top_z_m is not None:
            arrays[f"log{k}/grid_top_z_m"] = lg.grid.top_z_m
    meta = {
        "schema_version": SCHEMA_VERSION,
        "status": b.status,
        "param_labels": list(b.param_labels),
        "blocks": [list(x) for x in b.blocks],
        "time_offset_s": b.time_offset_s,
        "odometry_model": b.odometry_model,
        "odometry_params": list(b.odometry_params),
        "odometry_rate_hz": b.odometry_rate_hz,
        "floor_height_m": b.floor_height_m,
        "odometry_weight": b.odometry_weight,
        "sensors": [
            {
                "name": s.name,
                "type": s.type,
                "rate_hz": s.rate_hz,
                "range_m": list(s.range_m),
                "motion_weight": s.motion_weight,
                "plane_weight": s.plane_weight,
            }
            for s in b.sensors
        ],
        "logs": [
            {"name": lg.name, "last_stamp_ns": lg.last_stamp_ns, "grid_resolution_m": lg.grid.resolution_m}
            for lg in b.logs
        ],
        "extra": b.extra,
        "noise_scale": {g: list(k) for g, k in b.noise_scale.items()},
    }
    arrays["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez_compressed(buf, allow_pickle=False, **arrays)
    return buf.getvalue()


def _fix(run_dir: Path) -> str:
    return f"run `calibtool solve LOGS --out {run_dir}` with this version to write one"


def load_belief(run_dir: Path | str) -> Belief:
    """Read ``RUN_DIR/belief.npz``; :class:`PlanningError` (one line) when missing or unreadable."""
    run_dir = Path(run_dir)
    path = run_dir / BELIEF_FILE
    if not run_dir.is_dir():
        raise PlanningError(f"run directory {run_dir} not found; pass the --out directory of a solve")
    if not path.is_file():
        raise PlanningError(f"{run_dir} holds no {BELIEF_FILE} (the belief a solve saves); {_fix(run_dir)}")
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        meta = json.loads(str(a["meta"]))
    except (OSError, ValueError, KeyError) as err:
        raise PlanningError(f"{path} is not a readable belief file ({err}); {_fix(run_dir)}") from err
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise PlanningError(
            f"{path} has belief schema_version {version}, this calibtool reads {SCHEMA_VERSION};"
            f" {_fix(run_dir)}"
        )
    try:
        return _from_arrays(a, meta)
    except (KeyError, ValueError, TypeError) as err:
        raise PlanningError(f"{path} is incomplete ({err}); {_fix(run_dir)}") from err


def _from_arrays(a: dict[str, NDArray[Any]], meta: dict[str, Any]) -> Belief:
    sensors = tuple(
        SensorModel(
            s["name"],
            s["type"],
            float(s["rate_hz"]),
            np.asarray(a[f"sensor/{s['name']}/direction_mask"], bool),
            (float(s["range_m"][0]), float(s["range_m"][1])),
            float(s["motion_weight"]),
            float(s["plane_weight"]),
        )
        for s in meta["sensors"]
    )
    logs = []
    for k, lm in enumerate(meta["logs"]):
        kw = {name: a[f"log{k}/{name}"] for name in _LOG_ARRAYS}
        grid = Grid(
            a[f"log{k}/grid_origin_xy_m"],
            float(lm["grid_resolution_m"]),
            a[f"log{k}/grid_cells"],
            a.get(f"log{k}/grid_top_z_m"),
        )
        logs.append(LogBelief(name=lm["name"], last_stamp_ns=int(lm["last_stamp_ns"]), grid=grid, **kw))
    return Belief(
        status=meta["status"],
        param_labels=tuple(meta["param_labels"]),
        tolerances=a["tolerances"],
        estimated=a["estimated"],
        values_user=a["values_user"],
        sigma_user=a["sigma_user"],
        blocks=tuple((str(x[0]), str(x[1]), int(x[2])) for x in meta["blocks"]),
        covariance=a["covariance"],
        information=a["information"],
        prior_information=a["prior_information"],
        user_from_tangent=a["user_from_tangent"],
        T_base_sensor={s.name: a[f"sensor/{s.name}/T_base_sensor"] for s in sensors},
        time_offset_s={k: float(v) for k, v in meta["time_offset_s"].items()},
        odometry_model=meta["odometry_model"],
        odometry_params=tuple(meta["odometry_params"]),
        omega=a["omega"],
        odometry_rate_hz=float(meta["odometry_rate_hz"]),
        floor_height_m=float(meta["floor_height_m"]),
        odometry_weight=float(meta["odometry_weight"]),
        sensors=sensors,
        logs=tuple(logs),
        extra=dict(meta.get("extra", {})),
        noise_scale={g: tuple(float(v) for v in k) for g, k in meta.get("noise_scale", {}).items()},
    )
