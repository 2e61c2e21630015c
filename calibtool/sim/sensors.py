"""Simulated sensors ray-cast in a World: a spinning multi-beam LiDAR, a depth camera, a 2D laser.

Each sensor casts all rays of one message in a single ``World.cast`` call. Points are returned in
the sensor's cloud frame (``frame_id``) at the time each ray was cast: LiDAR columns and 2D laser
beams are cast from the pose at their own time (one helper, :func:`cast_from_moving_sensor`), so a
moving sweep is motion-distorted exactly as a real one, and meet the walking people where they
are at that time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.sim.extrinsics import R_BODY_OPTICAL
from calibtool.sim.specs import Laser2dSpec, LidarSpec, RgbdSpec
from calibtool.sim.world import RayHits, World

#: planar poses of base_link in the world at times (K,) ns -> yaw (K,) rad and positions (K, 3) m
PoseFn = Callable[[NDArray[np.int64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


def _rotate_z(v: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate vectors v (..., 3) about z by yaw, broadcast over v's leading axes."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty(np.broadcast_shapes(v.shape, (*np.shape(c), 3)))
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out


@dataclass(frozen=True)
class CloudFrame:
    """One simulated cloud, ready to write.

    stamp_ns / log_ns: header stamp and receive time, ns from the log start. points_xyz: (N, 3)
    float32 metres in ``frame_id`` (NaN rows = no return when organized). intensity (N,) float32
    or None; t_offsets_ns (N,) uint32 ns after stamp_ns or None; organized_hw (height, width) or None.
    """

    sensor: str
    topic: str
    frame_id: str
    stamp_ns: int
    log_ns: int
    points_xyz: NDArray[np.float32]
    intensity: NDArray[np.float32] | None
    t_offsets_ns: NDArray[np.uint32] | None
    organized_hw: tuple[int, int] | None

    @property
    def n_valid(self) -> int:
        """Number of returns (finite points)."""
        return int(np.isfinite(self.points_xyz[:, 0]).sum())


@dataclass(frozen=True)
class ScanFrame:
    """One simulated 2D laser scan, ready to write as a ``sensor_msgs/LaserScan``.

    stamp_ns / log_ns: header stamp (first beam) and receive time (last beam), ns from the log
    start. Beam i is at angle ``angle_min_rad + i * angle_increment_rad`` in ``frame_id``, measured
    at ``stamp + i * time_increment_s``. ranges_m (N,) float32 metres, +inf = no return, -inf =
    too close (or above ``range_max_m`` with ``no_return: above_max``); intensities (N,) float32,
    or empty when the sensor gives none.
    """

    sensor: str
    topic: str
    frame_id: str
    stamp_ns: int
    log_ns: int
    angle_min_rad: float
    angle_max_rad: float
    angle_increment_rad: float
    time_increment_s: float
    scan_time_s: float
    range_min_m: float
    range_max_m: float
    ranges_m: NDArray[np.float32]
    intensities: NDArray[np.float32]

    @property
    def n_valid(self) -> int:
        """Number of returns (ranges within [range_min_m, range_max_m])."""
        r = self.ranges_m
        return int(((r >= self.range_min_m) & (r <= self.range_max_m)).sum())


def cast_from_moving_sensor(
    world: World,
    poses: PoseFn,
    T_base_sensor: NDArray[np.float64],
    dirs_base: NDArray[np.float64],
    times_ns: NDArray[np.int64],
) -> RayHits:
    """Cast groups of rays, each group from the sensor's pose at its own time, in one call.

    dirs_base: (N, B, 3) ray directions in base_link axes, group n (a LiDAR column, a laser beam)
    cast at times_ns[n] (N,) ns from the log start. Returns the hits of the N * B rays in
    group-major order; ranges in units of each direction's length.
    """
    yaw, t_wb = poses(times_ns)
    # planar base: each group's directions are the base-frame directions turned by its yaw
    dirs_w = _rotate_z(dirs_base, yaw[:, None])  # (N, B, 3)
    t_ws = _rotate_z(T_base_sensor[:3, 3], yaw) + t_wb  # (N, 3)
    origins = np.broadcast_to(t_ws[:, None, :], dirs_w.shape)
    ray_times_ns = np.repeat(times_ns, dirs_base.shape[1])  # per ray, for the people
    return world.cast(origins.reshape(-1, 3), dirs_w.reshape(-1, 3), times_ns=ray_times_ns)


def _quantize(p: NDArray[np.float64], quantum_m: float) -> NDArray[np.float32]:
    """Coordinates or ranges (any shape) as float32, rounded to multiples of ``quantum_m`` (exact for
    powers of two)."""
    out = p.astype(np.float32)
    if quantum_m > 0:
        out *= np.float32(1.0 / quantum_m)
        np.rint(out, out=out)
        out *= np.float32(quantum_m)
    return out


def _frame_starts(offset_s: float, rate_hz: float, span_ns: int, duration_ns: int) -> NDArray[np.int64]:
    """Start times of frames lasting ``span_ns`` that fit in [0, duration_ns]."""
    period = 1e9 / rate_hz
    n = max(0, math.floor((duration_ns - span_ns - offset_s * 1e9) / period + 1e-9) + 1)
    return np.round(offset_s * 1e9 + period * np.arange(n)).astype(np.int64)


class LidarSim:
    """A spinning LiDAR: ``beams`` x ``azimuth_steps`` rays per sweep, turning counter-clockwise.

    Ray (column j, beam i) points along azimuth ``2 pi j / azimuth_steps`` and elevation ``e_i`` in
    the sensor frame and is cast at ``stamp + j * period / azimuth_steps``.
    """

    def __init__(
        self, name: str, spec: LidarSpec, T_base_sensor: NDArray[np.float64], rng: np.random.Generator
    ):
        self.name = name
        self.spec = spec
        self.T_base_sensor = T_base_sensor
        self.rng = rng
        e0, e1 = spec.elevation_deg
        elev = np.deg2rad(np.linspace(e0, e1, spec.beams) if spec.beams > 1 else np.array([(e0 + e1) / 2]))
        n = spec.azimuth_steps
        az = 2 * np.pi * np.arange(n) / n
        ce = np.cos(elev)
        #: (N, B, 3) unit ray directions in the sensor frame, column-major (time order)
        self.dirs = np.stack(
            [
                np.cos(az)[:, None] * ce[None, :],
                np.sin(az)[:, None] * ce[None, :],
                np.broadcast_to(np.sin(elev), (n, len(elev))),
            ],
            axis=-1,
        )
        self._dirs_base = self.dirs @ T_base_sensor[:3, :3].T  # (N, B, 3) in base_link axes
        self.period_ns = round(1e9 / spec.rate_hz)
        self.col_offsets_ns = np.round(np.arange(n) * (1e9 / spec.rate_hz) / n).astype(np.int64)
        self._t_off = np.repeat(self.col_offsets_ns, len(elev)).astype(np.uint32)  # per ray, time order

    @property
    def receive_delay_ns(self) -> int:
        """Receive time minus stamp of a message: the sweep is sent when it ends."""
        return self.period_ns

    def frame_stamps_ns(self, duration_ns: int) -> NDArray[np.int64]:
        """Sweep start stamps (from the log start) of sweeps that end within the recording."""
        return _frame_starts(self.spec.time_offset_s, self.spec.rate_hz, self.period_ns, duration_ns)

    def measure(self, stamp_ns: int, world: World, poses: PoseFn) -> CloudFrame:
        """Simulate the sweep starting at ``stamp_ns``."""
        spec = self.spec
        n_col, n_beam = self.dirs.shape[:2]
        hits = cast_from_moving_sensor(
            world, poses, self.T_base_sensor, self._dirs_base, stamp_ns + self.col_offsets_ns
        )
        noise = self.rng.standard_normal(n_col * n_beam)
        drop = self.rng.random(n_col * n_beam) < spec.dropout
        r = hits.range_m.astype(np.float64) + spec.range_noise_m * noise
        lo, hi = spec.range_m
        valid = np.isfinite(hits.range_m) & (r >= lo) & (r <= hi) & ~drop  # the measured range is gated
        pts = self.dirs.reshape(-1, 3) * r[:, None]
        inten = np.round(255.0 * hits.reflectivity * hits.cos_incidence).astype(np.float32)
        t_off = self._t_off
        pts_q = _quantize(pts, spec.quantum_m)
        if spec.organized:
            pts_q[~valid] = np.nan
            inten[~valid] = 0.0
            # rows = beams, columns = azimuth steps
            order = np.arange(n_col * n_beam).reshape(n_col, n_beam).T.reshape(-1)
            return CloudFrame(
                self.name,
                spec.topic,
                spec.frame_id,
                stamp_ns,
                stamp_ns + self.period_ns,
                pts_q[order],
                inten[order],
                t_off[order] if spec.point_time_field else None,
                (n_beam, n_col),
            )
        return CloudFrame(
            self.name,
            spec.topic,
            spec.frame_id,
            stamp_ns,
            stamp_ns + self.period_ns,
            pts_q[valid],
            inten[valid],
            t_off[valid] if spec.point_time_field else None,
            None,
        )


class DepthCameraSim:
    """A global-shutter depth camera: a pinhole grid of (height, width) rays cast at the stamp."""

    def __init__(
        self, name: str, spec: RgbdSpec, T_base_frame: NDArray[np.float64], rng: np.random.Generator
    ):
        self.name = name
        self.spec = spec
        self.T_base_frame = T_base_frame
        self.rng = rng
        w, h = spec.resolution
        tx = math.tan(math.radians(spec.fov_deg[0]) / 2)
        ty = math.tan(math.radians(spec.fov_deg[1]) / 2)
        xs = tx * (2 * (np.arange(w) + 0.5) / w - 1)
        ys = ty * (2 * (np.arange(h) + 0.5) / h - 1)
        gx, gy = np.meshgrid(xs, ys)
        d_opt = np.stack([gx, gy, np.ones_like(gx)], axis=-1).reshape(-1, 3)  # optical: z forward, depth = t
        #: (H*W, 3) ray directions in the cloud frame, scaled so that the optical z component is 1
        self.dirs = d_opt if spec.optical else d_opt @ R_BODY_OPTICAL.T
        self._dirs_base = self.dirs @ T_base_frame[:3, :3].T
        self.hw = (h, w)

    @property
    def receive_delay_ns(self) -> int:
        """Receive time minus stamp of a message: 0, the frame is sent at its exposure."""
        return 0

    def frame_stamps_ns(self, duration_ns: int) -> NDArray[np.int64]:
        """Exposure stamps (from the log start) within the recording."""
        return _frame_starts(self.spec.time_offset_s, self.spec.rate_hz, 0, duration_ns)

    def measure(self, stamp_ns: int, world: World, poses: PoseFn) -> CloudFrame:
        """Simulate the depth frame exposed at ``stamp_ns``."""
        spec = self.spec
        yaw, t_wb = poses(np.array([stamp_ns], dtype=np.int64))
        dirs_w = _rotate_z(self._dirs_base, yaw[0])
        t_ws = _rotate_z(self.T_base_frame[:3, 3], yaw[0]) + t_wb[0]
        hits = world.cast(np.broadcast_to(t_ws, dirs_w.shape), dirs_w, with_surface=False, times_ns=stamp_ns)
        n = len(self.dirs)
        noise = self.rng.standard_normal(n)
        drop = self.rng.random(n) < spec.dropout
        z_true = hits.range_m.astype(np.float64)  # direction has unit optical z: t_hit is the depth
        lo, hi = spec.range_m
        finite = np.isfinite(z_true)
        z = np.where(finite, z_true, 0.0)
        z_meas = z + spec.depth_noise_per_m * z * z * noise
        valid = finite & (z_meas >= lo) & (z_meas <= hi) & ~drop  # the measured depth is gated
        pts = _quantize(self.dirs * z_meas[:, None], spec.quantum_m)
        pts[~valid] = np.nan
        return CloudFrame(self.name, spec.topic, spec.frame_id, stamp_ns, stamp_ns, pts, None, None, self.hw)


class Laser2dSim:
    """A 2D laser scanner: ``spec.n_beams`` beams in the sensor's x-y plane, one at a time.

    Beam i points along angle ``angle_min_rad + i * angle_increment_rad`` (counter-clockwise from
    the sensor's x axis, ``angle_min_rad = -fov/2``) and is cast at ``stamp + beam_offsets_ns[i]``
    from the sensor pose at that time: the mirror turns once per ``1 / rate_hz``.
    """

    def __init__(
        self, name: str, spec: Laser2dSpec, T_base_sensor: NDArray[np.float64], rng: np.random.Generator
    ):
        self.name = name
        self.spec = spec
        self.T_base_sensor = T_base_sensor
        self.rng = rng
        n = spec.n_beams
        self.angle_increment_rad = math.radians(spec.increment_deg)
        self.angle_min_rad = -math.radians(spec.fov_deg) / 2
        #: (N,) beam angles in the sensor frame, rad, in time order
        self.angles_rad = self.angle_min_rad + self.angle_increment_rad * np.arange(n)
        #: (N, 3) unit beam directions in the sensor frame
        self.dirs = np.column_stack([np.cos(self.angles_rad), np.sin(self.angles_rad), np.zeros(n)])
        self._dirs_base = (self.dirs @ T_base_sensor[:3, :3].T)[:, None, :]  # (N, 1, 3) base_link axes
        self.period_ns = round(1e9 / spec.rate_hz)
        #: seconds between beams: the mirror turns ``increment_deg`` of 360 degrees per beam
        self.time_increment_s = spec.increment_deg / 360.0 / spec.rate_hz
        #: (N,) ns of each beam after the stamp
        self.beam_offsets_ns = np.round(np.arange(n) * (self.time_increment_s * 1e9)).astype(np.int64)

    @property
    def receive_delay_ns(self) -> int:
        """Receive time minus stamp of a message: the scan is sent after its last beam."""
        return int(self.beam_offsets_ns[-1])

    def frame_stamps_ns(self, duration_ns: int) -> NDArray[np.int64]:
        """Scan stamps (first beam, from the log start) of scans that end within the recording."""
        return _frame_starts(self.spec.time_offset_s, self.spec.rate_hz, self.receive_delay_ns, duration_ns)

    def measure(self, stamp_ns: int, world: World, poses: PoseFn) -> ScanFrame:
        """Simulate the scan whose first beam is at ``stamp_ns``."""
        spec = self.spec
        n = len(self.angles_rad)
        hits = cast_from_moving_sensor(
            world, poses, self.T_base_sensor, self._dirs_base, stamp_ns + self.beam_offsets_ns
        )
        noise = self.rng.standard_normal(n)
        drop = self.rng.random(n) < spec.dropout
        lo, hi = spec.range_m
        hit = np.isfinite(hits.range_m) & ~drop
        r = np.where(hit, hits.range_m.astype(np.float64) + spec.range_noise_m * noise, np.inf)
        too_close = r < lo  # the measured range is gated
        valid = ~too_close & (r <= hi)
        ranges = np.empty(n, dtype=np.float32)
        ranges[valid] = _quantize(r[valid], spec.quantum_m)
        if spec.no_return == "inf":
            ranges[~valid] = np.inf
            ranges[too_close] = -np.inf
        else:
            ranges[~valid] = np.nextafter(np.float32(hi), np.float32(np.inf))
        if spec.intensities:
            inten = np.round(255.0 * hits.reflectivity * hits.cos_incidence).astype(np.float32)
            inten[~valid] = 0.0
        else:
            inten = np.zeros(0, dtype=np.float32)
        return ScanFrame(
            self.name,
            spec.topic,
            spec.frame_id,
            stamp_ns,
            stamp_ns + self.receive_delay_ns,
            self.angle_min_rad,
            float(self.angles_rad[-1]),
            self.angle_increment_rad,
            self.time_increment_s,
            1.0 / spec.rate_hz,
            lo,
            hi,
            ranges,
            inten,
        )


SensorSim = LidarSim | DepthCameraSim | Laser2dSim
#: one message of a sensor
SensorFrame = CloudFrame | ScanFrame
