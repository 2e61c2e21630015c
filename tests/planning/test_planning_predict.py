"""Visibility of the saved planes' samples from predicted sensor poses: the vectorized test over
all poses at once agrees with the one-pose-at-a-time definition, occlusion included."""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.planning.belief import (
    DIRECTION_BIN_RAD,
    N_AZIMUTH_BINS,
    N_ELEVATION_BINS,
    SensorModel,
    direction_bins,
    view_cone,
)
from calibtool.planning.predict import (
    OCCLUSION_MARGIN_M,
    POLAR_BINS,
    SCAN_BAND_M,
    SeenParts,
    _visibility,
    visible_samples,
)


class _Sensors:
    """The part of a Belief visibility reads: the sensor models by name."""

    def __init__(self, *sensors: SensorModel) -> None:
        self.sensors = sensors

    def sensor_index(self, name: str) -> int:
        return next(i for i, s in enumerate(self.sensors) if s.name == name)


def _mask(el_deg: tuple[float, float], az_deg: tuple[float, float]) -> np.ndarray:
    e = (np.arange(N_ELEVATION_BINS) + 0.5) * DIRECTION_BIN_RAD - np.pi / 2
    a = (np.arange(N_AZIMUTH_BINS) + 0.5) * DIRECTION_BIN_RAD - np.pi
    el_ok = (e >= np.radians(el_deg[0])) & (e <= np.radians(el_deg[1]))
    az_ok = (a >= np.radians(az_deg[0])) & (a <= np.radians(az_deg[1]))
    return el_ok[:, None] & az_ok[None, :]


def _room(rng: np.random.Generator) -> SeenParts:
    """Four walls of a 6 x 4 m room and its floor as samples, a crate of occupied cells 0.6 m high
    and wall cells of any height."""
    walls = []
    for x0, y0, x1, y1, n in ((-3, -2, 3, -2, (0, 1)), (3, -2, 3, 2, (-1, 0)), (3, 2, -3, 2, (0, -1))):
        s = rng.uniform(0, 1, 150)
        z = rng.uniform(0.0, 2.0, 150)
        walls.append((np.column_stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0), z]), n))
    floor = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), np.zeros(200)])
    xyz = np.concatenate([w for w, _ in walls] + [floor])
    normal = np.concatenate(
        [np.tile([*n, 0.0], (150, 1)) for _, n in walls] + [np.tile([0, 0, 1.0], (200, 1))]
    )
    lm = np.repeat(np.arange(4), [150, 150, 150, 200])
    pillar = np.array([[x, y] for x in np.arange(0.5, 0.9, 0.1) for y in np.arange(-0.2, 0.2, 0.1)])
    wall_cells = np.column_stack([np.arange(-3, 3, 0.1), np.full(60, -2.0)])
    top = np.r_[np.full(len(pillar), 0.6), np.full(len(wall_cells), np.inf)]
    return SeenParts(xyz, lm, lm, normal, lm == 3, np.concatenate([pillar, wall_cells]), top)


def _visible_reference(model: SensorModel, parts: SeenParts, resolution_m: float, T, inc: float):
    """One pose at a time, every test on every sample (the definition); how many samples occlusion
    hid, and how many it would have hid if every occupied cell were of any height."""
    out = np.zeros((len(T), len(parts.xyz)), bool)
    hidden = hidden_2d = 0
    bin_rad = 2 * np.pi / POLAR_BINS
    for k, Tk in enumerate(T):
        rays = parts.xyz - Tk[:3, 3]
        Q = rays @ Tk[:3, :3]
        r = np.sqrt(np.sum(Q * Q, axis=1))
        e, a = direction_bins(Q)
        ok = (r >= model.range_m[0]) & (r <= model.range_m[1])
        if model.type == "laser2d":  # its scan plane: any elevation of the azimuths it saw, near the plane
            ok &= model.direction_mask.any(axis=0)[a] & (np.abs(Q[:, 2]) <= SCAN_BAND_M)
        else:
            ok &= model.view_mask[e, a]  # a depth camera: its view mirrored about its axis
        sin_inc = np.abs(np.sum(rays * parts.normal, axis=1)) / np.maximum(r, 1e-9)
        ok &= sin_inc >= np.sin(inc)
        d_occ = parts.occupied_xy - Tk[:2, 3]
        b_occ = ((np.arctan2(d_occ[:, 1], d_occ[:, 0]) + np.pi) / bin_rad).astype(np.intp) % POLAR_BINS
        dist_occ = np.hypot(d_occ[:, 0], d_occ[:, 1])
        for p in np.flatnonzero(ok & ~parts.floor):
            r2 = float(np.hypot(*rays[p, :2]))
            b = int((np.arctan2(rays[p, 1], rays[p, 0]) + np.pi) / bin_rad) % POLAR_BINS
            si = min(max(float(sin_inc[p]), 0.0), 1.0)
            tan_inc = max(si / max(np.sqrt(1.0 - si**2), 1e-9), 0.05)
            margin = OCCLUSION_MARGIN_M + resolution_m + r2 * bin_rad / tan_inc
            nearer = (b_occ == b) & (dist_occ < r2 - margin)
            # the ray's height where it passes each nearer cell, against the cell's top
            z_ray = Tk[2, 3] + (parts.xyz[p, 2] - Tk[2, 3]) * dist_occ[nearer] / r2
            hidden_2d += bool(nearer.any())
            if np.any(parts.occupied_top_z[nearer] >= z_ray):
                ok[p] = False
                hidden += 1
        out[k] = ok
    return out, hidden, hidden_2d


@pytest.mark.parametrize(
    ("kind", "el_deg", "az_deg", "rng_m"),
    [
        ("rgbd", (-25, 25), (-30, 30), (0.5, 4.0)),
        ("lidar", (-15, 15), (-180, 180), (0.3, 8.0)),
        ("rgbd", (-60, 10), (20, 110), (0.5, 5.0)),
        ("laser2d", (-3, 3), (-60, 60), (0.1, 6.0)),  # a narrow ring: samples off it still count
    ],
)
def test_visibility_of_many_poses_matches_the_one_pose_definition(kind, el_deg, az_deg, rng_m) -> None:
    rng = np.random.default_rng(7)
    parts = _room(rng)
    model = SensorModel("s", kind, 5.0, _mask(el_deg, az_deg), rng_m, 1.0)
    yaw = rng.uniform(-np.pi, np.pi, 25)
    tilt = rng.uniform(-0.4, 0.4, 25)
    T = np.tile(np.eye(4), (25, 1, 1))
    cy, sy, ct, st = np.cos(yaw), np.sin(yaw), np.cos(tilt), np.sin(tilt)
    R = np.zeros((25, 3, 3))  # yaw, then pitch: x forward, tilted up or down
    R[:, 0] = np.column_stack([cy * ct, -sy, cy * st])
    R[:, 1] = np.column_stack([sy * ct, cy, sy * st])
    R[:, 2] = np.column_stack([-st, np.zeros(25), ct])
    T[:, :3, :3] = R
    T[:, :3, 3] = np.column_stack([rng.uniform(-2.5, 2.5, 25), rng.uniform(-1.5, 1.5, 25), np.full(25, 0.5)])
    got = visible_samples(_Sensors(model), parts, 0.1, "s", T, np.radians(10.0))  # type: ignore[arg-type]
    want, hidden, hidden_2d = _visible_reference(model, parts, 0.1, T, np.radians(10.0))
    assert want.sum() > 100 and (want & ~parts.floor[None]).any() and hidden > 0
    if kind != "laser2d":  # (its samples near its scan plane, 0.5 m up, are hidden by the crate)
        assert hidden_2d > hidden  # some samples are seen over the crate
    np.testing.assert_array_equal(got, want)
    # the samples in each sensor frame and their ranges, as the plane moments read them
    ok, Q, r = _visibility(_Sensors(model), parts, 0.1, "s", T, np.radians(10.0))  # type: ignore[arg-type]
    np.testing.assert_array_equal(ok, want)
    rays = parts.xyz[None] - T[:, None, :3, 3]
    np.testing.assert_allclose(Q, np.einsum("kba,kpb->kpa", T[:, :3, :3], rays), rtol=0, atol=1e-12)
    np.testing.assert_allclose(r, np.linalg.norm(rays, axis=2), rtol=0, atol=1e-12)


def test_view_cone_holds_every_direction_of_the_mask() -> None:
    rng = np.random.default_rng(3)
    u = rng.normal(size=(200_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    e, a = direction_bins(u)
    for el_deg, az_deg in (((-25, 25), (-30, 30)), ((-60, 10), (150, 180)), ((-40, 80), (-10, 10))):
        mask = _mask(el_deg, az_deg)
        axis, cos_half = view_cone(mask)
        assert -1.0 < cos_half < 1.0
        inside = mask[e, a]
        assert inside.any() and np.all(u[inside] @ axis >= cos_half)
        assert not np.all(u @ axis >= cos_half)  # the cone excludes something
    # more than a hemisphere (a LiDAR's ring): no cone
    assert view_cone(_mask((-15, 15), (-180, 180)))[1] == -1.0
    assert view_cone(np.zeros((N_ELEVATION_BINS, N_AZIMUTH_BINS), bool))[1] == -1.0


def test_the_narrow_clock_offset_table_reads_as_the_full_reach_one() -> None:
    """The prediction's table holds a few cells around the offsets; at the offsets it gives the values
    and slopes of the table over the whole reach (min - 0.3 s to max + 0.3 s), node for node."""
    from calibtool.planning.predict import TIME_SHIFT_REACH_S, DrivePath, _time_shift_span
    from calibtool.solver.problem import TIME_SHIFT_STEP_S, TimeShiftTable

    t = np.linspace(0.0, 6.0, 121)
    path = DrivePath(t, np.column_stack([0.3 * t**2 / 6, np.sin(t)]), 0.4 * t**2)  # speeding up, turning

    def pose_at(q_ns):
        return path.poses(np.asarray(q_ns, np.int64) * 1e-9)

    stamps = np.array([0, 700_000_000, 2_500_000_000, 4_100_000_000, 6_000_000_000], np.int64)
    T_kf = pose_at(stamps)
    span = (0, 6_000_000_000)
    offsets = {"a": -0.0371, "b": 0.0029, "c": 0.0}
    full = TimeShiftTable.from_poses(
        stamps, T_kf, pose_at, span, min(offsets.values()) - TIME_SHIFT_REACH_S, max(offsets.values()) + 0.3
    )
    lo, hi = _time_shift_span(offsets.values())
    narrow = TimeShiftTable.from_poses(stamps, T_kf, pose_at, span, lo, hi)
    assert len(narrow.grid_s) < 30 < 300 < len(full.grid_s)
    assert lo <= min(offsets.values()) - TIME_SHIFT_STEP_S and hi >= max(offsets.values()) + TIME_SHIFT_STEP_S
    for i in range(len(stamps)):
        for tau in offsets.values():
            (v_full, d_full), (v_narrow, d_narrow) = full.at(i, tau), narrow.at(i, tau)
            np.testing.assert_allclose(v_narrow, v_full, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(d_narrow, d_full, rtol=1e-6, atol=1e-9)


def test_a_2d_laser_sees_samples_near_its_scan_plane_at_any_elevation() -> None:
    """Close to a wall, samples within the scan band lie at steep elevations: outside the ring of
    directions the laser returned, and still seen (its test is azimuth and band only)."""
    x, z = np.meshgrid(np.arange(-0.3, 0.301, 0.02), np.arange(0.35, 0.651, 0.02))
    xyz = np.column_stack([x.ravel(), np.full(x.size, -2.0), z.ravel()])
    n = len(xyz)
    parts = SeenParts(
        xyz,
        np.zeros(n, np.int64),
        np.zeros(n, np.intp),
        np.tile([0.0, 1.0, 0.0], (n, 1)),
        np.zeros(n, bool),
        np.zeros((0, 2)),
        np.zeros(0),
    )
    model = SensorModel("l", "laser2d", 10.0, _mask((-3, 3), (-20, 20)), (0.05, 6.0), 1.0)
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, :3] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # x forward along -y: at the wall
    T[:, :3, 3] = [[0.0, -1.8, 0.5], [0.05, -1.85, 0.48], [-0.1, -1.75, 0.52]]
    got = visible_samples(_Sensors(model), parts, 0.1, "l", T, np.radians(10.0))  # type: ignore[arg-type]
    want, _, _ = _visible_reference(model, parts, 0.1, T, np.radians(10.0))
    np.testing.assert_array_equal(got, want)
    k, p = np.nonzero(want)
    rays = xyz[p] - T[k, :3, 3]
    elevation = np.degrees(np.arctan2(np.abs(rays[:, 2]), np.hypot(rays[:, 0], rays[:, 1])))
    assert elevation.max() > 30.0  # well outside the ring and its view cone
