"""Predicted information of a drive: the measurements a new log would give, folded into the belief.

A candidate drive is solved, as ``calibtool solve`` solves a new log beside the old ones, with its
own poses and plane landmarks and the calibration shared. Its measurements are predicted from the
saved map: keyframes chosen as the front end chooses them, plane observations of the saved planes'
seen parts from each keyframe (field of view, range, incidence, occlusion by the grid, the front
end's plane limits), sensor-motion factors between keyframes and odometry between poses. Each goes
through the solver's own graph builder (``solver.graph.build_graph``: the same factors, noise
models, gates and clock-offset tables as ``solve``), linearized at the predicted values, where every
residual is zero (``planning.information``: the factors' own Jacobians, batched in numpy, without
building the graph). A drive is a sequence of chunks (primitives); after each chunk its poses are
marginalized except the last, so sequences sharing a prefix share its work (:class:`DriveState`).
The calibration information of the drive (Schur complement onto the calibration) adds to the
saved posterior information: exact under linearization, since the old logs touch the new one
only through the calibration.

Measurement model, calibrated on the solve's own plane observations (``Belief.logs[*].obs_*``):
a plane's inlier count is its visible sample count times the sensor's median ratio of inliers to
visible samples; its point noise is the sensor's median RMS (RGB-D: proportional to range); the
covariance is the front end's plane-fit covariance (``frontend.planes.plane_covariance``) of the
visible samples with that count and noise.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solveh_banded

from calibtool.config import CalibConfig
from calibtool.frontend.keyframes import select_keyframes
from calibtool.frontend.lines import LineFit, line_plane_covariance
from calibtool.frontend.planes import plane_covariances
from calibtool.geometry import inv_T
from calibtool.planning.belief import SHORT_RANGE_M, Belief, LogBelief, SensorModel, direction_bins
from calibtool.planning.information import predicted_information
from calibtool.solver import problem as sp
from calibtool.solver.graph import StartValues
from calibtool.solver.odometry import OdometryIntegrator, excitation, interval_sigmas

OCCLUSION_MARGIN_M = 0.15
"""A sample is hidden by an occupied cell nearer than it by more than this (plus the cell and
the angular bin's depth spread at the sample's incidence)."""
ODOMETRY_RATE_HZ_MAX = 100.0
MIN_SAMPLES = 4


# ------------------------------------------------------------------------------------ drive samples
@dataclass(frozen=True, eq=False)
class DrivePath:
    """A planned drive in the log's odom frame: t_s (N,) from 0, xy_m (N, 2), yaw_rad (N,); it
    starts where the drive so far ended."""

    t_s: NDArray[np.float64]
    xy_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]

    def poses(self, t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K, 4, 4) planar poses at times t_s (linear interpolation, held at the ends)."""
        t = np.clip(np.asarray(t_s, float), self.t_s[0], self.t_s[-1])
        x = np.interp(t, self.t_s, self.xy_m[:, 0])
        y = np.interp(t, self.t_s, self.xy_m[:, 1])
        th = np.interp(t, self.t_s, self._yaw_unwrapped)
        return planar_poses(x, y, th)

    @cached_property
    def _yaw_unwrapped(self) -> NDArray[np.float64]:
        return np.unwrap(self.yaw_rad)


def planar_poses(x: NDArray, y: NDArray, th: NDArray, z: float = 0.0) -> NDArray[np.float64]:
    """(K, 4, 4) poses from planar coordinates."""
    n = len(x)
    T = np.zeros((n, 16))  # filled by flat columns: faster than strided (n, 4, 4) writes
    c, s = np.cos(th), np.sin(th)
    T[:, 0], T[:, 1], T[:, 4], T[:, 5] = c, -s, s, c
    T[:, 10] = T[:, 15] = 1.0
    T[:, 3], T[:, 7], T[:, 11] = x, y, z
    return T.reshape(n, 4, 4)


# ------------------------------------------------------------------------------ measurement model
@dataclass(frozen=True, eq=False)
class SensorNoise:
    """Plane measurement model of one sensor: inliers per visible sample, point noise."""

    inliers_per_sample: float
    sigma2_m2: float
    sigma2_per_range2: float
    """Point variance per squared range (RGB-D); 0 for a LiDAR (constant ``sigma2_m2``)."""
    min_visible: float = MIN_SAMPLES
    """Visible samples a plane needs to be extracted: the least count at which predicting the
    solve's own keyframes gives no more planes than the front end extracted there."""

    def variance_m2(self, range_m: float) -> float:
        """Point-to-plane variance at ``range_m``."""
        return self.sigma2_m2 if self.sigma2_per_range2 <= 0 else self.sigma2_per_range2 * range_m**2

    def variances_m2(self, range_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`variance_m2` of each range of ``range_m``."""
        if self.sigma2_per_range2 <= 0:
            return np.full(len(range_m), self.sigma2_m2)
        return self.sigma2_per_range2 * np.asarray(range_m, float) ** 2


@dataclass(frozen=True, eq=False)
class MeasurementModel:
    """Everything the prediction needs besides the drive: belief, config, per-sensor noise."""

    belief: Belief
    log: LogBelief
    cfg: CalibConfig
    noise: dict[str, SensorNoise]
    parts: SeenParts
    """The last log's seen parts as most sensors see them (:meth:`SeenParts.of`)."""
    sensor_parts: dict[str, SeenParts]
    """Per sensor, the seen parts it is predicted on (:func:`seen_parts_for`)."""

    @staticmethod
    def of(belief: Belief, cfg: CalibConfig) -> MeasurementModel:
        """The model for planning from the belief's last log, calibrated on the solve's planes."""
        log = belief.logs[-1]
        parts = SeenParts.of(log)
        own = {s.name: seen_parts_for(log, s, parts) for s in belief.sensors}
        return MeasurementModel(belief, log, cfg, calibrate_noise(belief, cfg, own), parts, own)

    def parts_for(self, sensor: str) -> SeenParts:
        """The seen parts ``sensor`` is predicted on."""
        return self.sensor_parts.get(sensor, self.parts)

    def plane_weight(self, sensor: str) -> float:
        """The mean robust weight the solve gave ``sensor``'s planes (at most 1, at least 0.05)."""
        w = self.belief.sensors[self.belief.sensor_index(sensor)].plane_weight
        return float(min(max(w, 0.05), 1.0))

    def incidence_rad(self, sensor: str) -> float:
        """The front end's least incidence of a plane for ``sensor``'s type."""
        s = self.belief.sensors[self.belief.sensor_index(sensor)]
        return Extraction.of(self.cfg, s.type).min_incidence_rad


@dataclass(frozen=True)
class Extraction:
    """What the front end asks of a plane (or a 2D laser's line) before it keeps it, per sensor type:
    the least incidence, inliers and extent (the smaller in-plane spread's 2-sigma half width; a
    line's 2-sigma half length), at most ``max_planes`` per keyframe; ``tilt_sigma_rad`` > 0 for a
    2D laser, whose lines leave the plane's tilt unmeasured (:mod:`calibtool.frontend.lines`)."""

    min_incidence_rad: float
    min_inliers: int
    min_extent_m: float
    max_planes: int
    tilt_sigma_rad: float = 0.0

    @staticmethod
    def of(cfg: CalibConfig, sensor_type: str) -> Extraction:
        if sensor_type == "laser2d":
            ls = cfg.frontend.planes.laser2d
            return Extraction(
                ls.min_incidence_rad, ls.min_inliers, ls.min_length_m, ls.max_lines, ls.tilt_sigma_rad
            )
        ps = cfg.frontend.planes.for_type(sensor_type)
        return Extraction(ps.min_incidence_rad, ps.min_inliers, ps.min_extent_m, ps.max_planes)


SCAN_BAND_M = 0.1
"""A 2D laser sees the seen-part samples (10 cm voxels) within this distance of its scan plane."""

POLAR_BINS = 1440
"""Angular bins of the occlusion map around a sensor (0.25 degree)."""
MAX_SAMPLES_PER_LANDMARK = 120
SAMPLES_PER_RANGE = 12.0
"""A short-range sensor's (:data:`calibtool.planning.belief.SHORT_RANGE_M`) grid spacing is its
99th-percentile range over this (not below the seen parts' own 10 cm voxels): about as many
samples across its view at any range."""


@dataclass(frozen=True, eq=False)
class SeenParts:
    """The seen-part samples of one log's planes, thinned for speed, with what visibility needs:
    xyz (P, 3), landmark (P,) id, row (P,) index into the log's landmark arrays, normal (P, 3) of
    their plane, floor (P,) whether on the floor; occupied (O, 2) the grid's occupied cell centres
    and occupied_top_z (O,) the odom z of their tops (+inf: of any height)."""

    xyz: NDArray[np.float64]
    landmark: NDArray[np.int64]
    row: NDArray[np.intp]
    normal: NDArray[np.float64]
    floor: NDArray[np.bool_]
    occupied_xy: NDArray[np.float64]
    occupied_top_z: NDArray[np.float64]
    weight: NDArray[np.float64] | None = None

    def weights(self) -> NDArray[np.float64]:
        """(P,) how many of the seen part's voxel samples each kept sample stands for (1: all kept)."""
        return np.ones(len(self.xyz)) if self.weight is None else self.weight

    @staticmethod
    def of(log: LogBelief) -> SeenParts:
        """Every landmark's samples, at most :data:`MAX_SAMPLES_PER_LANDMARK` (evenly thinned)."""
        keep: list[NDArray[np.intp]] = []
        stands_for: list[NDArray[np.float64]] = []
        for j in log.landmark_ids:
            idx = np.flatnonzero(log.extent_landmark == j)
            step = max(int(np.ceil(len(idx) / MAX_SAMPLES_PER_LANDMARK)), 1)
            keep.append(idx[::step])
            stands_for.append(np.full(len(keep[-1]), len(idx) / max(len(keep[-1]), 1)))
        sel = np.concatenate(keep) if keep else np.zeros(0, np.intp)
        return SeenParts._select(log, sel, np.concatenate(stands_for) if stands_for else np.zeros(0))

    @staticmethod
    def on_grid(log: LogBelief, spacing_m: float) -> SeenParts:
        """Every landmark's samples thinned to one per cube of ``spacing_m``, each standing for its
        cube's share of the plane (weight 1: the area of a plane is then its cubes). A fixed count
        per plane leaves a hall's 30 m wall a sample every 1.5 m^2 and its floor one every 4 m^2: a
        depth camera 2 m from the wall sees a handful of them, or none, and its predicted planes
        come and go with the thinning. The seen parts' own samples are as dense as the sensor that
        saw each part saw it (a wall seen only by a LiDAR from far holds a fifth of the samples of
        the floor a camera saw near its path): counted, they would measure who saw a plane, not
        its area."""
        xyz = np.asarray(log.extent_xyz, float)
        if not len(xyz):
            return SeenParts._select(log, np.zeros(0, np.intp), np.zeros(0))
        cube = np.floor((xyz - xyz.min(axis=0)) / spacing_m).astype(np.int64)
        key = np.column_stack([np.asarray(log.extent_landmark, np.int64), cube])
        _, first = np.unique(key, axis=0, return_index=True)
        first = np.sort(first).astype(np.intp)
        return SeenParts._select(log, first, np.ones(len(first)))

    def near(self, T_odom_sensor: NDArray[np.float64], reach_m: float) -> SeenParts:
        """The samples within ``reach_m`` of some position of ``T_odom_sensor`` (K, 4, 4) in x and
        y (a box around them: what a sensor of that range can see from there), the rest dropped."""
        t = np.asarray(T_odom_sensor, float).reshape(-1, 4, 4)[:, :2, 3]
        if not len(t) or not len(self.xyz):
            return self
        lo, hi = t.min(axis=0) - reach_m, t.max(axis=0) + reach_m
        xy = self.xyz[:, :2]
        sel = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1))
        if len(sel) == len(self.xyz):
            return self
        return SeenParts(
            self.xyz[sel],
            self.landmark[sel],
            self.row[sel],
            self.normal[sel],
            self.floor[sel],
            self.occupied_xy,
            self.occupied_top_z,
            self.weights()[sel],
        )

    @staticmethod
    def _select(log: LogBelief, sel: NDArray[np.intp], stands_for: NDArray[np.float64]) -> SeenParts:
        lm = log.extent_landmark[sel]
        row = np.searchsorted(log.landmark_ids, lm)
        g = log.grid
        rr, cc = np.nonzero(g.cells == 1)
        occ = np.column_stack([cc + 0.5, rr + 0.5]) * g.resolution_m + g.origin_xy_m
        top = np.full(len(rr), np.inf) if g.top_z_m is None else np.asarray(g.top_z_m, float)[rr, cc]
        return SeenParts(
            log.extent_xyz[sel].astype(float),
            lm,
            row,
            log.landmark_coeffs[row, :3],
            log.landmark_is_floor[row],
            occ,
            np.where(np.isnan(top), np.inf, top),
            stands_for,
        )


def seen_parts_for(log: LogBelief, model: SensorModel, coarse: SeenParts | None = None) -> SeenParts:
    """The seen-part samples ``model``'s sensor is predicted on: a short-range sensor's own grid
    (:meth:`SeenParts.on_grid`), any other's :meth:`SeenParts.of` (``coarse`` when given)."""
    hi = float(model.range_m[1])
    if 0.0 < hi < SHORT_RANGE_M:
        return SeenParts.on_grid(log, max(hi / SAMPLES_PER_RANGE, 0.1))
    return SeenParts.of(log) if coarse is None else coarse


def visible_samples(
    belief: Belief,
    parts: SeenParts,
    resolution_m: float,
    sensor: str,
    T_odom_sensor: NDArray[np.float64],
    min_incidence_rad: float,
) -> NDArray[np.bool_]:
    """(K, P) which samples of ``parts`` ``sensor`` would see from each pose ``T_odom_sensor``
    (K, 4, 4): inside its ranges and directions, not grazing, not behind an occupied cell (the
    floor is never occluded). An occupied cell hides a sample when the ray to it passes the cell
    below the cell's top: a camera sees a wall over a low crate."""
    return _visibility(belief, parts, resolution_m, sensor, T_odom_sensor, min_incidence_rad)[0]


def _visibility(  # type: ignore[no-untyped-def]
    belief: Belief,
    parts: SeenParts,
    resolution_m: float,
    sensor: str,
    T_odom_sensor: NDArray[np.float64],
    min_incidence_rad: float,
):
    """:func:`visible_samples`, with the samples in each sensor frame (K, P, 3) and their ranges
    (K, P), m, that it computes on the way (the plane moments reuse them)."""
    model = belief.sensors[belief.sensor_index(sensor)]
    P = parts.xyz
    T = np.asarray(T_odom_sensor, float)
    R, t = T[:, :3, :3], T[:, :3, 3]
    rays = P[None, :, :] - t[:, None, :]  # (K, P, 3) in odom
    Q = np.matmul(rays, R)  # in the sensor frame: Q[k, p] = R[k]^T rays[k, p]
    Q2 = Q * Q
    r = np.sqrt(Q2[..., 0] + Q2[..., 1] + Q2[..., 2])  # np.sum's own order over the 3, without its overhead
    ok = (r >= model.range_m[0]) & (r <= model.range_m[1])
    axis, cos_half = model.cone  # no direction outside it is in the direction mask
    if cos_half > -1.0 and model.type != "laser2d":  # (a 2D laser's test below ignores elevation)
        ok &= Q @ axis >= cos_half * r
    # the other tests on the (pose, sample) pairs in range and in the cone only
    kk, pp = np.nonzero(ok)
    q = Q[kk, pp]
    e, a = direction_bins(q)
    if model.type == "laser2d":  # its scan plane: the azimuths it saw, samples near the plane
        azimuths: NDArray[np.bool_] = np.any(np.asarray(model.direction_mask, bool), axis=0)
        keep = azimuths[a] & (np.abs(q[:, 2]) <= SCAN_BAND_M)
    else:
        keep = model.view_mask[e, a]
    kk, pp = kk[keep], pp[keep]
    ray, rk = rays[kk, pp], r[kk, pp]
    sin_inc = np.abs(np.sum(ray * parts.normal[pp], axis=1)) / np.maximum(rk, 1e-9)
    keep = sin_inc >= np.sin(min_incidence_rad)
    kk, pp, ray, rk, sin_inc = kk[keep], pp[keep], ray[keep], rk[keep], sin_inc[keep]
    ok = np.zeros_like(ok)
    ok[kk, pp] = True
    if not len(parts.occupied_xy):
        return ok, Q, r
    # occlusion, every pose at once: the nearest occupied cell per polar bin around each sensor
    bin_rad = 2 * np.pi / POLAR_BINS
    wall = ~parts.floor[pp]
    kw, w, d, si = kk[wall], pp[wall], ray[wall, :2], np.clip(sin_inc[wall], 0.0, 1.0)
    if not len(kw):
        return ok, Q, r
    # kw is sorted (np.nonzero's row-major order, filtered): the poses with a visible wall sample,
    # and each sample's place among them, without sorting again
    new_pose = np.r_[True, kw[1:] != kw[:-1]]
    poses, at_pose = kw[new_pose], np.cumsum(new_pose) - 1
    r2 = np.hypot(d[:, 0], d[:, 1])
    # an occupied cell hides only nearer than the farthest visible wall sample: the cells beyond it
    # (with a metre to spare) change no bin's verdict
    reach2 = (float(r2.max()) + 1.0) ** 2
    dx = parts.occupied_xy[None, :, 0] - t[poses, None, 0]  # (K', O)
    dy = parts.occupied_xy[None, :, 1] - t[poses, None, 1]
    ko, oo = np.nonzero(dx * dx + dy * dy <= reach2)
    dx, dy = dx[ko, oo], dy[ko, oo]
    b_occ = ((np.arctan2(dy, dx) + np.pi) / bin_rad).astype(np.intp) % POLAR_BINS + POLAR_BINS * ko
    d_occ = np.hypot(dx, dy)
    # the slope of each cell's top seen from the sensor; a sample is hidden by a nearer cell of its
    # bin whose top slope is at least the slope of the ray to the sample
    slope_occ = (parts.occupied_top_z[oo] - t[poses[ko], 2]) / np.maximum(d_occ, 1e-9)
    bb = ((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / bin_rad).astype(np.intp) % POLAR_BINS
    tan_inc = np.maximum(si / np.maximum(np.sqrt(1.0 - si**2), 1e-9), 0.05)
    margin = OCCLUSION_MARGIN_M + resolution_m + r2 * bin_rad / tan_inc
    slope_sample = (parts.xyz[w, 2] - t[kw, 2]) / np.maximum(r2, 1e-9)
    hidden = _hidden_by_skyline(b_occ, d_occ, slope_occ, at_pose * POLAR_BINS + bb, r2 - margin, slope_sample)
    ok[kw[hidden], w[hidden]] = False
    return ok, Q, r


_SLOPE_CAP = 1e3  # steeper is vertical: an obstacle of any height
_KEY_SPAN_M = 1e3  # the distance span of one polar bin's sort keys


def _hidden_by_skyline(
    bin_occ: NDArray[np.intp],
    dist_occ: NDArray[np.float64],
    slope_occ: NDArray[np.float64],
    bin_sample: NDArray[np.intp],
    before_m: NDArray[np.float64],
    slope_sample: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Whether some occupied cell of each sample's bin nearer than ``before_m`` has a top slope at
    least the sample's: the prefix maximum of the slope by distance within each bin."""
    out = np.zeros(len(bin_sample), bool)
    if not len(bin_occ) or not len(bin_sample):
        return out
    order = np.lexsort((dist_occ, bin_occ))
    b, dist = bin_occ[order], dist_occ[order]
    slope = np.clip(slope_occ[order], -_SLOPE_CAP, _SLOPE_CAP)
    # one running maximum over all bins: each bin's slopes lifted above the previous bins'
    group = np.cumsum(np.r_[True, b[1:] != b[:-1]]) - 1
    lift = group * (4.0 * _SLOPE_CAP)
    running = np.maximum.accumulate(slope + lift) - lift
    # the cells of the sample's bin nearer than before_m: one search on (bin, distance) keys
    # (distances are below _KEY_SPAN_M: the reach of any sensor; the keys stay exact to a micrometre)
    key = b * _KEY_SPAN_M + np.minimum(dist, _KEY_SPAN_M / 2)
    start = np.searchsorted(b, bin_sample, side="left")
    end = np.searchsorted(key, bin_sample * _KEY_SPAN_M + np.minimum(before_m, _KEY_SPAN_M / 2), side="left")
    has = end > start
    out[has] = running[end[has] - 1] >= np.minimum(slope_sample[has], _SLOPE_CAP)
    return out


def calibrate_noise(
    belief: Belief, cfg: CalibConfig, last_parts: dict[str, SeenParts] | None = None
) -> dict[str, SensorNoise]:
    """Per sensor: the median inliers per visible area (the samples' weights) and point noise of
    the solve's planes. ``last_parts``: each sensor's :func:`seen_parts_for` of the last log, when
    already made (the rest are made here)."""
    out: dict[str, SensorNoise] = {}
    coarse = [SeenParts.of(lg) for lg in belief.logs]
    last = len(belief.logs) - 1
    for k, s in enumerate(belief.sensors):
        parts = [
            last_parts[s.name]
            if last_parts is not None and i == last and s.name in last_parts
            else seen_parts_for(lg, s, c)
            for i, (lg, c) in enumerate(zip(belief.logs, coarse, strict=True))
        ]
        inc = Extraction.of(cfg, s.type).min_incidence_rad
        ratios, sig2, sig2_r2 = [], [], []
        for lg, sp_ in zip(belief.logs, parts, strict=True):
            rows = [
                r
                for r in np.flatnonzero(lg.obs_sensor == k)
                if lg.obs_n_inliers[r] > 0 and np.isfinite(lg.obs_rms_m[r])
            ]
            if not rows:
                continue
            T = lg.obs_T_odom_sensor[rows]
            # once per keyframe pose (a keyframe holds several of the rows)
            _, first, back = np.unique(T.reshape(len(T), 16), axis=0, return_index=True, return_inverse=True)
            vis_all = visible_samples(belief, sp_, lg.grid.resolution_m, s.name, T[first], inc)[back.ravel()]
            for row, Tk, vis in zip(rows, T, vis_all, strict=True):
                vis = vis & (sp_.landmark == lg.obs_landmark[row])
                if vis.sum() >= MIN_SAMPLES:
                    rms = float(lg.obs_rms_m[row])
                    ratios.append(int(lg.obs_n_inliers[row]) / float(sp_.weights()[vis].sum()))
                    rng = float(np.mean(np.linalg.norm(sp_.xyz[vis] - Tk[:3, 3], axis=1)))
                    sig2.append(rms**2)
                    sig2_r2.append(rms**2 / max(rng, 0.1) ** 2)
        rgbd = s.type == "rgbd"
        density = float(np.median(ratios)) if ratios else 0.0
        settings = Extraction.of(cfg, s.type)
        out[s.name] = SensorNoise(
            inliers_per_sample=density,
            sigma2_m2=float(np.median(sig2)) if sig2 else 0.0,
            sigma2_per_range2=float(np.median(sig2_r2)) if (rgbd and sig2_r2) else 0.0,
            min_visible=_detection_threshold(belief, parts, k, inc, settings, density),
        )
    return out


def _detection_threshold(  # type: ignore[no-untyped-def]
    belief: Belief, parts: list[SeenParts], k: int, inc: float, settings, density: float
) -> float:
    """The visible-sample count from which the front end extracted a plane, calibrated on the
    solve's keyframes of sensor ``k``: the least count (not below the one ``min_inliers`` and the
    inlier density imply) at which as many planes are predicted there as were extracted. Counting
    only extracted planes (the density) would make weakly seen planes look extracted."""
    base = max(float(MIN_SAMPLES), settings.min_inliers / density) if density > 0 else float(MIN_SAMPLES)
    counts_all, observed = [], 0
    name = belief.sensors[k].name
    for lg, sp_ in zip(belief.logs, parts, strict=True):
        rows = np.flatnonzero(lg.obs_sensor == k)
        if not len(rows):
            continue
        observed += len(rows)
        T = lg.obs_T_odom_sensor[rows].reshape(len(rows), 16)
        _, first = np.unique(np.round(T, 9), axis=0, return_index=True)  # one per keyframe
        poses = lg.obs_T_odom_sensor[rows[np.sort(first)]]
        vis = visible_samples(belief, sp_, lg.grid.resolution_m, name, poses, inc)
        kk, pp = np.nonzero(vis)
        L = len(lg.landmark_ids)
        cell = kk * L + sp_.row[pp]
        raw = np.bincount(cell, minlength=len(poses) * L)
        area = np.bincount(cell, weights=sp_.weights()[pp], minlength=len(poses) * L)
        counts_all.append(np.where(raw >= MIN_SAMPLES, area, 0.0).reshape(len(poses), L))
    if not counts_all or observed == 0:
        return base

    def predicted(thr: float) -> int:  # per log: its landmarks differ
        return sum(int(np.minimum((c >= thr).sum(axis=1), settings.max_planes).sum()) for c in counts_all)

    values = np.unique(np.concatenate([c.ravel() for c in counts_all]))
    for thr in [base, *values[values > base].astype(float)]:
        if predicted(thr) <= observed:
            return float(thr)
    return float(values.max() + 1)


# --------------------------------------------------------------------------------- chunk problems
@dataclass(frozen=True, eq=False)
class Layout:
    """Variables of a dense information matrix: calibration (first ``n_calib`` coordinates, the
    belief's tangent order), landmarks by id (3 each, in ``landmarks`` order), then the end pose (6)."""

    n_calib: int
    landmarks: tuple[int, ...]
    has_end: bool

    @property
    def size(self) -> int:
        return self.n_calib + 3 * len(self.landmarks) + (6 if self.has_end else 0)

    def landmark_slice(self, j: int) -> slice:
        a = self.n_calib + 3 * self.landmarks.index(j)
        return slice(a, a + 3)

    @property
    def end_slice(self) -> slice:
        a = self.n_calib + 3 * len(self.landmarks)
        return slice(a, a + 6)


@dataclass(frozen=True, eq=False)
class DriveState:
    """The new log's information after a prefix of primitives (poses but the last marginalized).

    t_end_s: prefix duration. T_end: (4, 4) pose where it ends. seen: (sensor, landmark) pairs
    predicted so far (for words about what the world lacks)."""

    layout: Layout
    information: NDArray[np.float64]
    T_end: NDArray[np.float64]
    t_end_s: float
    seen: frozenset[tuple[str, int]] = frozenset()
    n_planes: int = 0


def initial_state(model: MeasurementModel) -> DriveState:
    """Before the drive: no information, no landmark, the robot at the log's last pose."""
    lay = Layout(model.belief.n_calib, (), False)
    return DriveState(lay, np.zeros((lay.size, lay.size)), np.asarray(model.log.T_odom_last, float), 0.0)


def extend(model: MeasurementModel, state: DriveState, path: DrivePath) -> DriveState:
    """The state after driving ``path`` (in odom, times from 0, starting at ``state.T_end``)."""
    first = not state.layout.has_end
    chunk = _chunk_problem(model, state, path, first)
    if chunk is None:
        return state
    problem, start, integrators, seen, n_planes = chunk
    H, lm_ids = predicted_information(problem, start, integrators, continuation=not first)
    n_poses = problem.trajectories[0].n_poses
    # merge with the prefix: calibration, landmarks (union), the prefix's end = this chunk's pose 0
    all_lm = tuple(sorted(set(state.layout.landmarks) | set(lm_ids)))
    n_c = state.layout.n_calib
    n_keep = n_c + 3 * len(all_lm)
    size = n_keep + 6 * n_poses
    ic = np.concatenate(
        [
            np.arange(n_c),
            *(np.arange(n_c + 3 * all_lm.index(j), n_c + 3 * all_lm.index(j) + 3) for j in lm_ids),
            np.arange(n_keep, size),
        ]
    )
    A = np.zeros((size, size))
    A[np.ix_(ic, ic)] += H
    if state.layout.has_end:
        idx_prev = list(range(n_c))
        for j in state.layout.landmarks:
            a = n_c + 3 * all_lm.index(j)
            idx_prev += [a, a + 1, a + 2]
        idx_prev += list(range(n_keep, n_keep + 6))  # pose 0 of this chunk
        ip = np.array(idx_prev)
        A[np.ix_(ip, ip)] += state.information
    keep_idx = np.r_[np.arange(n_keep), np.arange(size - 6, size)]
    elim_idx = np.arange(n_keep, size - 6)
    info = schur(A, keep_idx, elim_idx)
    T_end = np.asarray(problem.trajectories[0].T_odom_base_init[-1], float)
    return DriveState(
        Layout(n_c, all_lm, True),
        info,
        T_end,
        state.t_end_s + float(path.t_s[-1]),
        state.seen | seen,
        state.n_planes + n_planes,
    )


def schur(A: NDArray[np.float64], keep: NDArray[np.intp], elim: NDArray[np.intp]) -> NDArray[np.float64]:
    """Information of ``keep`` with ``elim`` marginalized out of information ``A``.

    The eliminated poses form a chain (odometry, motion factors a second apart): their block is
    banded, and a banded Cholesky solve costs a small fraction of a dense one."""
    Akk = A[np.ix_(keep, keep)]
    if not len(elim):
        return Akk
    Ake = A[np.ix_(keep, elim)]
    Aee = A[np.ix_(elim, elim)]
    Aee = 0.5 * (Aee + Aee.T)
    Aee[np.diag_indices(len(elim))] += 1e-12 * max(float(np.trace(Aee)) / len(elim), 1.0)
    rows, cols = np.nonzero(np.triu(Aee))
    band = int((cols - rows).max()) if len(rows) else 0
    n = len(elim)
    if band < n // 3:
        ab = np.zeros((band + 1, n))
        for k in range(band + 1):
            ab[band - k, k:] = np.diagonal(Aee, k)
        X = solveh_banded(ab, Ake.T, check_finite=False)
    else:
        X = np.linalg.solve(Aee, Ake.T)
    out = Akk - Ake @ X
    return np.asarray(0.5 * (out + out.T))


def calibration_covariance_user(model: MeasurementModel, state: DriveState) -> NDArray[np.float64]:
    """(C, C) predicted posterior covariance of the calibration in user units after ``state``."""
    b = model.belief
    c = b.n_calib
    info = b.calib_information()
    if state.layout.size > c:
        info = info + schur(state.information, np.arange(c), np.arange(c, state.layout.size))
    else:
        info = info + state.information
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    cov = (V / np.clip(w, 1e-300, None)) @ V.T
    J = b.user_from_tangent
    return np.asarray(J @ cov @ J.T)


def _chunk_problem(model: MeasurementModel, state: DriveState, path: DrivePath, first: bool):  # type: ignore[no-untyped-def]
    """The solver problem of one chunk of the new log with its predicted measurements."""
    b, cfg, log = model.belief, model.cfg, model.log
    T0 = state.T_end
    T_path = path.poses(path.t_s)  # in odom, starting where the prefix ended
    T_path[:, 2, 3] = float(T0[2, 3])
    t_ns = np.round(path.t_s * 1e9).astype(np.int64)
    t_ns, uniq = np.unique(t_ns, return_index=True)
    T_path = T_path[uniq]
    if len(t_ns) < 2 or t_ns[-1] <= 0:
        return None
    z0 = float(T0[2, 3])

    def base_at(q_ns: ArrayLike) -> NDArray[np.float64]:
        T = path.poses(
            np.asarray(q_ns, np.int64).astype(np.float64) * 1e-9
        )  # planar: linear in x, y and heading
        T[:, 2, 3] = z0
        return T

    kf = cfg.frontend.keyframes
    sensor_keys: dict[str, NDArray[np.int64]] = {}
    for s in b.sensors:
        if s.rate_hz <= 0:
            continue
        stamps = np.arange(0, t_ns[-1] + 1, round(1e9 / s.rate_hz), dtype=np.int64)
        keys = stamps[select_keyframes(stamps, base_at, kf)]
        if not first:
            keys = keys[keys > 0]
        sensor_keys[s.name] = keys
    stamps = np.unique(np.concatenate([np.array([0, t_ns[-1]], np.int64), *sensor_keys.values()]))
    T_kf = base_at(stamps)
    pose_of = {int(t): i for i, t in enumerate(stamps)}
    # odometry increments at the odometry rate between consecutive keyframes
    rate = min(b.odometry_rate_hz if b.odometry_rate_hz > 0 else ODOMETRY_RATE_HZ_MAX, ODOMETRY_RATE_HZ_MAX)
    increments = _increments(model, base_at, stamps, rate)
    times_table = None
    tau = dict(b.time_offset_s)
    if tau:
        lo, hi = _time_shift_span(tau.values())
        times_table = sp.TimeShiftTable.from_poses(
            stamps, T_kf, base_at, (int(t_ns[0]), int(t_ns[-1])), lo, hi
        )
    odo = _odometry_spec(model)
    omega = np.asarray(b.omega, float)
    noise_cfg = cfg.solver.odometry_noise
    integrator = OdometryIntegrator(
        odo.model, increments, excitation(odo.model, increments, omega, noise_cfg), odo.track_width_m
    )
    # the solver's interval sigmas, widened by the share of information its robust kernel kept
    w_odo = min(max(b.odometry_weight, 0.05), 1.0)
    sig = interval_sigmas(integrator.integrate(odo.initial_vector()), noise_cfg) / np.sqrt(w_odo)
    traj = sp.TrajectoryData("next", stamps, T_kf, increments, sig, time_shifts=times_table)
    planes: list[sp.PlaneMeasurement] = []
    motions: list[sp.SensorMotionObs] = []
    seen: set[tuple[str, int]] = set()
    lm_used: dict[int, sp.LandmarkInit] = {}
    for s in b.sensors:
        if s.name not in sensor_keys:
            continue
        keys = sensor_keys[s.name]
        X = b.T_base_sensor[s.name]
        settings = Extraction.of(cfg, s.type)
        noise = model.noise[s.name]
        rows = [pose_of[int(t)] for t in keys]
        T_os = _sensor_poses(T_kf, times_table, np.array(rows, np.intp), tau.get(s.name, 0.0)) @ X
        for i, obs in zip(
            rows, _observations(model, s.name, T_os.reshape(-1, 4, 4), settings, noise), strict=True
        ):
            for j, coeffs, cov in obs:
                planes.append(sp.PlaneMeasurement("next", i, s.name, j, coeffs, cov))
                seen.add((s.name, j))
                k = int(np.flatnonzero(log.landmark_ids == j)[0])
                lm_used[j] = sp.LandmarkInit(j, log.landmark_coeffs[k], bool(log.landmark_is_floor[k]))
        motions += _motion_obs(model, s.name, keys, pose_of, T_kf, times_table, tau.get(s.name, 0.0))
    problem = sp.CalibProblem(
        _sensor_specs(b),
        odo,
        (traj,),
        tuple(motions),
        tuple(planes),
        {("next", j): v for j, v in lm_used.items()},
        float(b.floor_height_m),
        cfg.solver,
        dict(b.noise_scale),
    )
    start = StartValues(
        {k: np.asarray(v, float) for k, v in b.T_base_sensor.items()},
        omega,
        {"next": T_kf},
        {("next", j): np.asarray(v.coeffs_world, float) for j, v in lm_used.items()},
        {k: float(v) for k, v in tau.items()},
    )
    integrators = {"next": integrator}
    return problem, start, integrators, frozenset(seen), len(planes)


TIME_SHIFT_REACH_S = 0.3
"""The clock-offset table's lattice starts this far below the least offset (as it always has)."""


def _time_shift_span(offsets_s: Iterable[float]) -> tuple[float, float]:
    """``(lo_s, hi_s)`` of the clock-offset table a chunk needs: the prediction reads it only at
    the current offsets (the information is taken at the estimate), so a few cells of the lattice
    ``min - TIME_SHIFT_REACH_S + k * TIME_SHIFT_STEP_S`` around them, not the whole reach: the same
    nodes, so the same values and slopes, at a hundredth of the cost."""
    tau = [float(v) for v in offsets_s]
    step = sp.TIME_SHIFT_STEP_S
    base = min(tau) - TIME_SHIFT_REACH_S
    k_lo = int(np.floor((min(tau) - base) / step)) - 2
    k_hi = int(np.floor((max(tau) - base) / step)) + 3
    return base + k_lo * step, base + k_hi * step


def _sensor_poses(
    T_kf: NDArray, table: sp.TimeShiftTable | None, rows: NDArray[np.intp], tau_s: float
) -> NDArray[np.float64]:
    """(K, 4, 4) base poses of keyframes ``rows`` (of ``T_kf``) shifted by the clock offset
    ``tau_s`` (``T_kf[i] * Delta_i(tau)``, the table's own interpolation); unshifted without one."""
    T = np.asarray(T_kf, float)[rows]
    if table is None or not len(rows):
        return T
    shifts = np.array([table.at(int(i), tau_s)[0] for i in rows])
    return np.asarray(T @ planar_poses(shifts[:, 0], shifts[:, 1], shifts[:, 2]), float)


def _observations(model: MeasurementModel, sensor: str, T_os: NDArray, settings, noise: SensorNoise):  # type: ignore[no-untyped-def]
    """Per pose of ``T_os`` (K, 4, 4): the planes (landmark, coeffs in the sensor frame (4,),
    covariance (4, 4)) the sensor would fit there: those with enough predicted inliers and
    extent, the most populous first, at most the front end's ``max_planes``."""
    log = model.log
    K = len(T_os)
    found: list[list[tuple[int, NDArray, NDArray]]] = [[] for _ in range(K)]
    if noise.inliers_per_sample <= 0 or K == 0:
        return found
    s_model = model.belief.sensors[model.belief.sensor_index(sensor)]
    parts = model.parts_for(sensor).near(T_os, float(s_model.range_m[1]))
    vis, Q_sensor, range_m = _visibility(
        model.belief, parts, log.grid.resolution_m, sensor, T_os, model.incidence_rad(sensor)
    )
    L = len(log.landmark_ids)
    kk, pp = np.nonzero(vis)
    bins = kk * L + parts.row[pp]
    counts = np.bincount(bins, minlength=K * L).reshape(K, L)
    area = np.bincount(bins, weights=parts.weights()[pp], minlength=K * L).reshape(K, L)
    ok = (area >= max(noise.min_visible, MIN_SAMPLES)) & (counts >= MIN_SAMPLES)
    if not ok.any():
        return found
    T_so = np.linalg.inv(T_os)
    ck, cl = np.nonzero(ok)
    g = ck * L + cl
    # the moments of the samples of the planes that count, per (keyframe, plane): slot of g
    slot = np.full(K * L, -1, np.intp)
    slot[g] = np.arange(len(g))
    s_vis = slot[bins]
    use = s_vis >= 0
    kk, pp, s_vis = kk[use], pp[use], s_vis[use]
    P = Q_sensor[kk, pp]  # the visible samples in the sensor frame (visibility computed them)
    sums = np.column_stack([np.bincount(s_vis, weights=P[:, a], minlength=len(g)) for a in range(3)])
    outer = np.empty((len(g), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            outer[:, a, b] = outer[:, b, a] = np.bincount(s_vis, weights=P[:, a] * P[:, b], minlength=len(g))
    ranges = np.bincount(s_vis, weights=range_m[kk, pp], minlength=len(g))
    n_vis = counts[ck, cl].astype(float)
    c = sums / n_vis[:, None]
    S = outer - n_vis[:, None, None] * c[:, :, None] * c[:, None, :]
    q = log.landmark_coeffs[cl]  # planes in odom, into each keyframe's sensor frame
    R_so, t_so = T_so[ck, :3, :3], T_so[ck, :3, 3]
    n = np.matmul(R_so, q[:, :3, None])[:, :, 0]
    d = q[:, 3] - np.sum(n * t_so, axis=1)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    E = np.stack([e1, np.cross(n, e1)], axis=2)  # (G, 3, 2) in-plane basis
    n_pred = area[ck, cl] * noise.inliers_per_sample
    sigma2 = noise.variances_m2(ranges / n_vis)
    if settings.tilt_sigma_rad > 0:  # a 2D laser: the line its scan plane cuts from each plane
        wide, cov = _line_covariances(n, c, S, n_vis, n_pred, sigma2, settings)
    else:
        w2, V2 = np.linalg.eigh(np.transpose(E, (0, 2, 1)) @ S @ E)  # ascending
        wide = 2.0 * np.sqrt(np.maximum(w2[:, 0], 0.0) / n_vis) >= settings.min_extent_m
        axes = np.concatenate([E @ V2[:, :, 1:2], E @ V2[:, :, 0:1], n[:, :, None]], axis=2)
        eig = np.stack([w2[:, 1], w2[:, 0], np.zeros(len(g))], axis=1) * (n_pred / n_vis)[:, None]
        cov = plane_covariances(axes, c, eig, np.round(n_pred), sigma2)
    # the solver adds a noise floor F to each plane's tangent covariance; a robust weight w keeps
    # w of the information of the sum: (C + F) / w = (C / w + (1 / w - 1) F) + F
    w = model.plane_weight(sensor)
    if w < 1.0:
        fl = model.cfg.solver.plane_noise
        floor4 = np.zeros((len(g), 4, 4))
        floor4[:, :3, :3] = fl.floor_normal_rad**2 * (np.eye(3) - n[:, :, None] * n[:, None, :])
        floor4[:, 3, 3] = fl.floor_distance_m**2
        cov = cov / w + (1.0 / w - 1.0) * floor4
    coeffs = np.column_stack([n, d])
    order = np.lexsort((cl, -n_vis, ck))  # per keyframe, the most populous first
    for i in order:
        if wide[i] and len(found[ck[i]]) < settings.max_planes:
            found[ck[i]].append((int(log.landmark_ids[cl[i]]), coeffs[i], cov[i]))
    return found


def _line_covariances(  # type: ignore[no-untyped-def]
    n: NDArray, c: NDArray, S: NDArray, n_vis: NDArray, n_pred: NDArray, sigma2: NDArray, settings
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Per predicted line (planes ``n`` (G, 3) in the scan frame, visible samples' centroid ``c``
    (G, 3) and scatter ``S`` (G, 3, 3)): whether it is long enough, and the (4, 4) covariance the
    front end gives it (:func:`calibtool.frontend.lines.line_plane_covariance`, the same model)."""
    nxy = n[:, :2] / np.maximum(np.linalg.norm(n[:, :2], axis=1, keepdims=True), 1e-9)
    u = np.column_stack([-nxy[:, 1], nxy[:, 0]])
    along = np.einsum("ga,gab,gb->g", u, S[:, :2, :2], u)  # samples' scatter along the line
    wide = 2.0 * np.sqrt(np.maximum(along, 0.0) / n_vis) >= settings.min_extent_m
    cov = np.empty((len(n), 4, 4))
    for i in range(len(n)):
        N = max(round(float(n_pred[i])), 3)
        fit = LineFit(nxy[i], 0.0, u[i], c[i, :2], float(along[i] * N / n_vis[i]), N, float(sigma2[i]))
        cov[i] = line_plane_covariance(fit, settings.tilt_sigma_rad)
    return wide, cov


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _motion_obs(  # type: ignore[no-untyped-def]
    model: MeasurementModel, sensor: str, keys, pose_of, T_kf, table, tau_s: float
) -> list[sp.SensorMotionObs]:
    b, cfg = model.belief, model.cfg
    s = b.sensors[b.sensor_index(sensor)]
    mcfg = getattr(cfg.solver.motion, s.type)
    if not mcfg.use or s.motion_weight <= 0 or len(keys) < 2:
        return []
    base_ns = round(cfg.frontend.motion_factors.baseline_s * 1e9)
    j = np.searchsorted(keys, keys + base_ns)
    i = np.flatnonzero(j < len(keys))
    X = b.T_base_sensor[sensor]
    w = s.motion_weight
    pi = np.array([pose_of[int(keys[a])] for a in i], np.intp)
    pj = np.array([pose_of[int(keys[c])] for c in j[i]], np.intp)
    S_i = _sensor_poses(T_kf, table, pi, tau_s) @ X
    S_j = _sensor_poses(T_kf, table, pj, tau_s) @ X
    out = []
    for a, c, Si, Sj in zip(pi, pj, S_i, S_j, strict=True):
        out.append(
            sp.SensorMotionObs(
                "next",
                sensor,
                int(a),
                int(c),
                inv_T(Si) @ Sj,
                mcfg.sigma_translation_m / np.sqrt(w),
                mcfg.sigma_rotation_rad / np.sqrt(w),
            )
        )
    return out


def _increments(model: MeasurementModel, base_at, stamps: NDArray[np.int64], rate_hz: float):  # type: ignore[no-untyped-def]
    """Raw odometry sub-steps of each keyframe interval at ``rate_hz``, as the robot would record
    them (the true motion through the current bias estimate)."""
    n = np.maximum(np.ceil(np.diff(stamps) * rate_hz / 1e9).astype(np.int64), 1)
    t = np.concatenate(
        [np.linspace(a, c, k + 1)[:-1] for a, c, k in zip(stamps[:-1], stamps[1:], n, strict=True)]
        + [stamps[-1:]]
    )
    t = np.round(t).astype(np.int64)
    T = base_at(t)
    rel = np.einsum("kji,kjl->kil", T[:-1, :3, :3], T[1:, :3, :3])
    dth = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
    dp = np.einsum("kji,kj->ki", T[:-1, :3, :3], T[1:, :3, 3] - T[:-1, :3, 3])[:, :2]
    b = model.belief
    om = np.asarray(b.omega, float)
    if b.odometry_model == "twist_scale":
        steps = np.column_stack([dp[:, 0] / om[0], dp[:, 1] / om[0], (dth - om[2] * dp[:, 0]) / om[1]])
    else:
        r_l, r_r, track = om
        d = dp[:, 0]
        steps = np.column_stack([(d - dth * track / 2) / r_l, (d + dth * track / 2) / r_r])
    return tuple(np.split(steps, np.cumsum(n)[:-1]))


def _sensor_specs(b: Belief) -> tuple[sp.SensorSpec, ...]:
    return tuple(
        sp.SensorSpec(
            s.name,
            s.name,
            s.type,
            np.asarray(b.T_base_sensor[s.name], float),
            time_offset_init_s=float(b.time_offset_s.get(s.name, 0.0)),
        )
        for s in b.sensors
    )


def _odometry_spec(model: MeasurementModel) -> sp.OdometrySpec:
    b, oc = model.belief, model.cfg.robot.odometry
    init = dict(zip(b.odometry_params, (float(v) for v in b.omega), strict=True))
    sig = dict.fromkeys(b.odometry_params, 1.0)
    track = oc.diff_drive.track_width_m if b.odometry_model == "twist_scale" else None
    return sp.OdometrySpec(b.odometry_model, init, sig, track)  # type: ignore[arg-type]
