"""2D laser scanners: presets, beam timing, geometry against the world, no-return values, logs.

The geometry is checked analytically in an empty box room (inner wall faces at x = +-3, y = +-2.5):
each beam's range is the distance from the laser's TRUE pose at that beam's own time (from the
truth file and the TUM trajectory) to the first wall along the beam.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from calibtool.errors import SimulationError
from calibtool.geometry import T_from_xyz_rpy
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world
from calibtool.sim.sensors import Laser2dSim, ScanFrame
from calibtool.sim.truth import load_truth, load_tum, truth_T

#: an empty 6 m x 5 m room: inner wall faces at x = +-3, y = +-2.5 (the laser beams stay below 2.5 m)
BOX_ROOM: dict[str, Any] = {
    "name": "box_room",
    "floor": {"size_m": [8.0, 7.0]},
    "enclosure": {"size_m": [6.0, 5.0], "height_m": 2.5, "thickness_m": 0.1, "reflectivity": 0.6},
}
WALLS = ((0, 3.0), (0, -3.0), (1, 2.5), (1, -2.5))  # (axis, coordinate) of each inner face
EXACT = {"range_noise_m": 0.0, "dropout": 0.0, "quantum_m": 0.0}
LASER = {
    "type": "laser2d",
    "topic": "/scan",
    "frame_id": "laser_link",
    "mount": {"translation_m": [0.2, 0.0, 0.3]},
}


def _wall_range(origins: NDArray[np.float64], dirs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (K,) from points inside the box room along unit directions (K, 3) to its walls."""
    t = np.full(len(origins), np.inf)
    for axis, c in WALLS:
        with np.errstate(divide="ignore", invalid="ignore"):
            tk = (c - origins[:, axis]) / dirs[:, axis]
        t = np.where((tk > 0) & (tk < t), tk, t)
    return t


def _laser_only(laser: dict[str, Any]) -> dict[str, Any]:
    return {"sensors": {"re05": None, "kinect": None, "xtion": None, "laser": {**LASER, **laser}}}


def _setup(
    laser: dict[str, Any], motion: dict[str, Any], world: dict[str, Any] | None = None, seed: int = 0
) -> Any:
    robot = load_robot("jeeves", _laser_only(laser))
    return prepare(load_world(world or BOX_ROOM), robot, load_motion(motion), seed=seed)


def _expected(setup: Any, sim: Laser2dSim, beam_times_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """True ranges (N,) of the beams cast at beam_times_ns (N,) from the setup's true poses."""
    yaw, t_wb = setup.world_poses(beam_times_ns)
    T = sim.T_base_sensor
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    origins = t_wb + R @ T[:3, 3]
    dirs = np.einsum("kij,jl,kl->ki", R, T[:3, :3], sim.dirs)
    return _wall_range(origins, dirs)


# ---------------------------------------------------------------------------------------------- presets
@pytest.mark.parametrize(
    ("robot", "beams", "rate_hz", "fov_deg", "range_max_m"),
    [("jeeves_laser2d", 1081, 40.0, 270.0, 30.0), ("laser2d_base", 360, 5.0, 360.0, 5.0)],
)
def test_presets_beam_counts_and_rates(
    robot: str, beams: int, rate_hz: float, fov_deg: float, range_max_m: float
) -> None:
    spec = load_robot(robot).sensors["laser"]
    sim = Laser2dSim("laser", spec, np.eye(4), np.random.default_rng(0))  # type: ignore[arg-type]
    assert (spec.n_beams, spec.rate_hz, spec.fov_deg, spec.range_m[1]) == (
        beams,
        rate_hz,
        fov_deg,
        range_max_m,
    )
    assert len(sim.angles_rad) == beams
    assert sim.angle_min_rad == pytest.approx(-math.radians(fov_deg) / 2)
    # one beam every increment of a full mirror turn per scan period
    assert sim.time_increment_s == pytest.approx(1.0 / rate_hz / (360.0 / spec.increment_deg))
    assert sim.beam_offsets_ns[-1] == round((beams - 1) * sim.time_increment_s * 1e9)
    if fov_deg == 360.0:  # a full turn has no beam twice
        assert sim.angles_rad[-1] + sim.angle_increment_rad == pytest.approx(math.pi)
    else:
        assert sim.angles_rad[-1] == pytest.approx(math.radians(fov_deg) / 2)


def test_preset_keys_given_win_and_bad_values_are_refused() -> None:
    r = load_robot("laser2d_base", {"sensors": {"laser": {"rate_hz": 10.0}}})
    laser = r.sensors["laser"]
    assert (laser.rate_hz, laser.range_m) == (10.0, (0.15, 5.0))  # type: ignore[union-attr]
    with pytest.raises(SimulationError, match=r"sensors\.laser\.preset.*hokuyo_utm30lx"):
        load_robot("laser2d_base", {"sensors": {"laser": {"preset": "sick"}}})
    with pytest.raises(SimulationError, match=r"fov_deg 100\.0 must be a whole number of increment_deg 0\.3"):
        load_robot("laser2d_base", {"sensors": {"laser": {"fov_deg": 100.0, "increment_deg": 0.3}}})


# ---------------------------------------------------------------------------------------------- geometry
def test_scan_geometry_with_per_beam_times_while_spinning(limits: dict[str, float]) -> None:
    motion = {
        "limits": limits,
        "primitives": [{"spin": {"angle_rad": 2.0}}, {"straight": {"distance_m": 0.5}}],
    }
    setup = _setup({**EXACT, "mount": {"translation_m": [0.3, 0.1, 0.3]}}, motion, seed=1)
    sim = setup.sensors["laser"]
    assert isinstance(sim, Laser2dSim)
    stamps = sim.frame_stamps_ns(setup.duration_ns)
    worst_deskewed, worst_at_stamp = 0.0, 0.0
    for stamp in stamps[:: max(1, len(stamps) // 20)]:
        f = sim.measure(int(stamp), setup.world, setup.world_poses)
        assert isinstance(f, ScanFrame)
        assert np.all(np.isfinite(f.ranges_m))  # a closed room: every beam hits a wall
        beam_t = int(stamp) + np.round(np.arange(len(f.ranges_m)) * f.time_increment_s * 1e9).astype(np.int64)
        worst_deskewed = max(worst_deskewed, float(np.abs(f.ranges_m - _expected(setup, sim, beam_t)).max()))
        at_stamp = _expected(setup, sim, np.full(len(beam_t), int(stamp)))
        worst_at_stamp = max(worst_at_stamp, float(np.abs(f.ranges_m - at_stamp).max()))
    assert worst_deskewed < 1e-4
    assert worst_at_stamp > 0.02  # the beams are NOT all measured at the stamp: deskewing matters


def test_range_noise_has_its_sigma(limits: dict[str, float]) -> None:
    motion = {"limits": limits, "primitives": [{"wait": {"duration_s": 1.0}}]}
    setup = _setup({"range_noise_m": 0.01, "dropout": 0.0, "quantum_m": 0.0}, motion, seed=2)
    sim = setup.sensors["laser"]
    f = sim.measure(0, setup.world, setup.world_poses)
    beam_t = np.round(np.arange(len(f.ranges_m)) * f.time_increment_s * 1e9).astype(np.int64)
    res = f.ranges_m - _expected(setup, sim, beam_t)
    assert 0.009 < np.std(res) < 0.011 and abs(np.mean(res)) < 0.002


def test_no_return_too_close_dropout_and_intensities(limits: dict[str, float]) -> None:
    motion = {"limits": limits, "primitives": [{"wait": {"duration_s": 1.0}}]}
    laser = {**EXACT, "range_m": [2.6, 3.5], "mount": {"translation_m": [0.0, 0.0, 0.3]}}
    setup = _setup(laser, motion)
    sim = setup.sensors["laser"]
    f = sim.measure(0, setup.world, setup.world_poses)
    true_r = _expected(setup, sim, np.zeros(len(f.ranges_m), np.int64))
    near, far = true_r < 2.59, true_r > 3.51
    inside = (true_r > 2.61) & (true_r < 3.49)
    assert near.any() and far.any() and inside.any()
    assert np.all(f.ranges_m[near] == -np.inf) and np.all(f.ranges_m[far] == np.inf)
    assert np.all(np.isfinite(f.ranges_m[inside]))
    assert f.n_valid == int(np.isfinite(f.ranges_m).sum())
    # intensity 255 * reflectivity * cos(incidence) for returns, 0 otherwise
    assert np.all(f.intensities[~np.isfinite(f.ranges_m)] == 0.0)
    assert np.all(f.intensities[inside] > 0) and f.intensities.max() <= round(255 * 0.6)

    above = _setup({**laser, "no_return": "above_max", "intensities": False}, motion)
    g = above.sensors["laser"].measure(0, above.world, above.world_poses)
    bad = ~inside & ~(np.abs(true_r - 2.6) < 0.01) & ~(np.abs(true_r - 3.5) < 0.01)
    assert np.all(g.ranges_m[bad & (near | far)] > np.float32(3.5))
    assert np.all(np.isfinite(g.ranges_m)) and len(g.intensities) == 0
    assert g.n_valid == int(inside.sum() + ((g.ranges_m <= 3.5) & ~inside & (g.ranges_m >= 2.6)).sum())

    dropped = _setup({**laser, "dropout": 0.3}, motion)
    h = dropped.sensors["laser"].measure(0, dropped.world, dropped.world_poses)
    lost = h.ranges_m[inside] == np.inf
    assert 0.2 < lost.mean() < 0.4


def test_tilted_laser_meets_the_floor(limits: dict[str, float]) -> None:
    motion = {"limits": limits, "primitives": [{"wait": {"duration_s": 1.0}}]}
    pitch = 0.2  # down by 0.2 rad: the forward beams meet the floor at h / tan(pitch)
    laser = {**EXACT, "mount": {"translation_m": [0.0, 0.0, 0.3], "rotation_rpy_rad": [0.0, pitch, 0.0]}}
    setup = _setup(laser, motion)
    f = setup.sensors["laser"].measure(0, setup.world, setup.world_poses)
    ahead = int(np.argmin(np.abs(setup.sensors["laser"].angles_rad)))
    assert f.ranges_m[ahead] == pytest.approx(0.3 / math.sin(pitch), abs=1e-4)


# ---------------------------------------------------------------------------------------------- logs
def _scans(log: Path) -> list[tuple[int, Any]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([log]) as r:
        conns = [c for c in r.connections if c.msgtype == "sensor_msgs/msg/LaserScan"]
        return [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conns)]


def _true_planar(tum: Path, truth: dict[str, Any], t_ns: NDArray[np.int64]) -> tuple[Any, Any]:
    """True base_link yaw (K,) and position (K, 3) in the world at absolute times (K,), from the files."""
    stamps, poses = load_tum(tum)
    yaw = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    t = t_ns.astype(np.float64)
    s = stamps.astype(np.float64)
    x, y, th = (np.interp(t, s, v) for v in (poses[:, 0, 3], poses[:, 1, 3], yaw))
    ow = truth["scenario"]["odom_in_world"]
    T_wo = T_from_xyz_rpy(ow["translation_m"], ow["rotation_rpy_rad"])
    p_odom = np.column_stack([x, y, np.full(len(x), poses[0, 2, 3]), np.ones(len(x))])
    return th + math.atan2(T_wo[1, 0], T_wo[0, 0]), (p_odom @ T_wo.T)[:, :3]


@pytest.mark.parametrize(("fmt", "name"), [("mcap", "scan"), ("bag", "scan.bag"), ("db3", "scan_db3")])
def test_logged_scans_match_the_world_from_the_truth_files(
    tmp_path: Path, fmt: str, name: str, limits: dict[str, float]
) -> None:
    from calibtool.pipeline.simulate import simulate

    motion = {
        "limits": limits,
        "primitives": [{"spin": {"angle_rad": 1.5}}, {"arc": {"radius_m": 0.8, "angle_rad": 0.6}}],
    }
    laser = {**EXACT, "mount": {"translation_m": [0.25, -0.05, 0.3]}, "stamp_error_s": 0.02, "rate_hz": 10.0}
    s = simulate(
        BOX_ROOM,
        "laser2d_base",
        motion,
        tmp_path / name,
        fmt=fmt,  # type: ignore[arg-type]
        seed=3,
        robot_overrides={"sensors": {"laser": laser}},
        truth_rate_hz=1000.0,
        start_pose=None,
    )
    truth = load_truth(s.truth_path)
    entry = truth["sensors"]["laser"]
    assert entry["frame_id"] == "laser_link" and entry["time_offset_s"] == pytest.approx(-0.02)
    T_bl = truth_T(entry)
    assert np.allclose(T_bl[:3, 3], [0.25, -0.05, 0.3]) and np.allclose(T_bl[:3, :3], np.eye(3))
    scans = _scans(s.log_path)
    assert len(scans) == s.message_counts["/scan"] > 20
    worst = 0.0
    for log_ns, m in scans:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        n = len(m.ranges)
        assert m.header.frame_id == "laser_link" and n == 360 and len(m.intensities) == n
        assert m.scan_time == pytest.approx(0.1) and m.time_increment == pytest.approx(0.1 / 360)
        assert (m.range_min, m.range_max) == pytest.approx((0.15, 5.0))
        # received after the last beam (time_increment is float32: a few ns off the ns grid)
        assert abs(log_ns - (stamp + (n - 1) * m.time_increment * 1e9)) < 10
        # the beam's true time: header stamp + the truth's clock offset + i * time_increment
        t = stamp + round(entry["time_offset_s"] * 1e9) + np.round(np.arange(n) * m.time_increment * 1e9)
        yaw, p = _true_planar(s.trajectory_path, truth, t.astype(np.int64))
        a = m.angle_min + np.arange(n) * m.angle_increment
        d_l = np.column_stack([np.cos(a), np.sin(a), np.zeros(n)]) @ T_bl[:3, :3].T
        c, sn = np.cos(yaw), np.sin(yaw)
        dirs = np.column_stack([c * d_l[:, 0] - sn * d_l[:, 1], sn * d_l[:, 0] + c * d_l[:, 1], d_l[:, 2]])
        o = T_bl[:3, 3]
        origins = p + np.column_stack([c * o[0] - sn * o[1], sn * o[0] + c * o[1], np.full(n, o[2])])
        r = np.asarray(m.ranges, np.float64)
        worst = max(worst, float(np.abs(r - _wall_range(origins, dirs)).max()))
    assert worst < 1e-3


def test_same_seed_same_scans_other_seed_differs(tmp_path: Path, limits: dict[str, float]) -> None:
    from calibtool.pipeline.simulate import simulate

    motion = {"limits": limits, "primitives": [{"spin": {"angle_rad": 0.5}}]}
    runs = []
    for k, seed in enumerate((5, 5, 6)):
        (tmp_path / str(k)).mkdir()  # the same log name in each: the name is inside the files
        runs.append(simulate(BOX_ROOM, "laser2d_base", motion, tmp_path / str(k) / "log", seed=seed))
    raw = [(r.log_path / "log.mcap").read_bytes() for r in runs]
    assert raw[0] == raw[1]
    assert runs[0].truth_path.read_bytes() == runs[1].truth_path.read_bytes()
    a, c = _scans(runs[0].log_path), _scans(runs[2].log_path)
    assert len(a) == len(c) and not np.array_equal(a[0][1].ranges, c[0][1].ranges)
