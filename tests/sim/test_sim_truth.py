"""Ground truth is consistent with the log: known planes land where they should with the TRUE
extrinsic and trajectory, and do not with the NOMINAL (/tf_static) one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibtool.geometry import T_from_xyz_rpy, interpolate_T, pose_error, transform_points
from calibtool.pipeline.simulate import simulate
from calibtool.sim.truth import load_truth, load_tum, truth_T


def _world_points(
    cloud: Any,
    T_base_sensor: np.ndarray,
    stamps: np.ndarray,
    Ts: np.ndarray,
    T_world_odom: np.ndarray,
    per_point: bool = True,
) -> np.ndarray:
    ok = np.isfinite(cloud.xyz[:, 0])
    q = cloud.point_stamps_ns[ok] if per_point else np.full(ok.sum(), cloud.stamp_ns)
    T_ob = interpolate_T(stamps, Ts, q)
    p_base = transform_points(T_base_sensor, cloud.xyz[ok])
    p_odom = np.einsum("kij,kj->ki", T_ob[:, :3, :3], p_base) + T_ob[:, :3, 3]
    return transform_points(T_world_odom, p_odom)


@pytest.fixture(scope="module")
def truth(short_log: Any) -> dict[str, Any]:
    return load_truth(short_log.truth_path)


@pytest.fixture(scope="module")
def trajectory(short_log: Any, truth: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    return load_tum(short_log.truth_path.parent / truth["trajectory_tum"])


def _T_world_odom(truth: dict[str, Any]) -> np.ndarray:
    o = truth["scenario"]["odom_in_world"]
    return T_from_xyz_rpy(o["translation_m"], o["rotation_rpy_rad"])


@pytest.mark.parametrize("sensor", ["re05", "kinect", "xtion"])
def test_floor_points_land_on_the_floor(
    sensor: str, truth: dict[str, Any], trajectory: Any, short_clouds: list[Any]
) -> None:
    stamps, Ts = trajectory
    frame = truth["sensors"][sensor]["frame_id"]
    clouds = [c for c in short_clouds if c.frame_id == frame]
    assert len(clouds) >= 10
    T_true = truth_T(truth["sensors"][sensor])
    T_nom = truth_T(truth["nominal"][sensor])
    T_wo = _T_world_odom(truth)
    z_true, z_nom = [], []
    for c in clouds:
        p_true = _world_points(c, T_true, stamps, Ts, T_wo)
        p_nom = _world_points(c, T_nom, stamps, Ts, T_wo)
        # floor hits: low, away from the walls (x = +-3, y = +-2.5) and the crate (x, y > 1.6, 1.1)
        x, y = p_true[:, 0], p_true[:, 1]
        inside = (np.abs(x) < 2.7) & (np.abs(y) < 2.2) & ~((x > 1.4) & (y > 0.9))
        floor = (np.abs(p_true[:, 2]) < 0.15) & inside
        z_true.append(p_true[floor, 2])
        z_nom.append(p_nom[floor, 2])
    zt, zn = np.concatenate(z_true), np.concatenate(z_nom)
    assert len(zt) > 500
    # within the noise: LiDAR 12 mm along rays meeting the floor at <= 30 deg (<= 6 mm in z);
    # depth sigma = k z^2 is a few mm at these ranges
    assert abs(np.median(zt)) < 0.002
    assert np.sqrt(np.mean(zt**2)) < 0.009
    # the hand-measured mounting (4 cm, 3 deg off) misses the floor by centimetres
    assert np.median(np.abs(zn)) > 0.015


def test_wall_points_land_on_the_wall(
    truth: dict[str, Any], trajectory: Any, short_clouds: list[Any]
) -> None:
    stamps, Ts = trajectory
    T_true = truth_T(truth["sensors"]["re05"])
    T_nom = truth_T(truth["nominal"]["re05"])
    T_wo = _T_world_odom(truth)
    d_true, d_nom = [], []
    for c in (c for c in short_clouds if c.frame_id == "re05_link"):
        pt = _world_points(c, T_true, stamps, Ts, T_wo)
        pn = _world_points(c, T_nom, stamps, Ts, T_wo)
        # the -x wall (inner face x = -3), away from floor and ceiling edges
        sel = (pt[:, 0] < -2.8) & (pt[:, 2] > 0.2) & (pt[:, 2] < 2.3) & (np.abs(pt[:, 1]) < 2.3)
        d_true.append(pt[sel, 0] + 3.0)
        d_nom.append(pn[sel, 0] + 3.0)
    dt, dn = np.concatenate(d_true), np.concatenate(d_nom)
    assert len(dt) > 200
    assert abs(np.median(dt)) < 0.003
    assert np.std(dt) < 0.02
    assert np.std(dn) > 1.5 * np.std(dt) or abs(np.median(dn)) > 0.01


def test_lidar_sweeps_are_motion_distorted(
    truth: dict[str, Any], trajectory: Any, short_clouds: list[Any]
) -> None:
    """While spinning, per-point times are needed: one pose per sweep smears the wall."""
    stamps, Ts = trajectory
    T_true = truth_T(truth["sensors"]["re05"])
    T_wo = _T_world_odom(truth)
    spread_pp, spread_one = [], []
    for c in (c for c in short_clouds if c.frame_id == "re05_link"):
        t_rel = (c.stamp_ns - stamps[0]) * 1e-9
        if not 0.8 < t_rel < 1.4:  # turning at full rate in the spin
            continue
        for per_point, out in ((True, spread_pp), (False, spread_one)):
            p = _world_points(c, T_true, stamps, Ts, T_wo, per_point)
            sel = (p[:, 2] > 0.3) & (p[:, 2] < 2.2) & (np.abs(p[:, 0] + 3.0) < 0.4) & (np.abs(p[:, 1]) < 2.0)
            out.append(np.sqrt(np.mean((p[sel, 0] + 3.0) ** 2)))
    assert spread_pp, "no sweep while spinning"
    assert np.median(spread_pp) < 0.02
    assert np.median(spread_one) > 2 * np.median(spread_pp)


def test_lidar_time_field(short_clouds: list[Any]) -> None:
    for c in (c for c in short_clouds if c.frame_id == "re05_link"):
        t = c.point_stamps_ns - c.stamp_ns
        assert t.min() >= 0 and t.max() < 100_000_000  # within one 10 Hz sweep
        assert np.all(np.diff(t) >= 0)  # points in firing order
        assert c.log_ns == c.stamp_ns + 100_000_000  # received at the end of the sweep
        assert c.field_names == ("x", "y", "z", "intensity", "t")
        assert (
            c.intensity is not None
            and c.intensity.max() > 10
            and np.all(c.intensity == np.round(c.intensity))
        )


def test_depth_clouds_are_organized_optical(truth: dict[str, Any], short_clouds: list[Any]) -> None:
    kin = [c for c in short_clouds if c.frame_id == "kinect_depth_optical_frame"]
    assert kin
    for c in kin:
        assert (c.height, c.width, c.is_dense) == (24, 32, False)
        z = c.xyz[:, 2]
        ok = np.isfinite(z)
        assert 0 < ok.sum() < len(z)  # some no-returns (range, dropout)
        assert z[ok].min() >= 0.5 - 0.01 and z[ok].max() <= 4.5 + 0.1  # optical z forward = depth
    # optical convention: y down -> image rows near the bottom (large y) see the floor, which is
    # closer than what the top rows see
    c = kin[0]
    grid = c.xyz.reshape(24, 32, 3)
    top, bottom = np.nanmedian(grid[:4, :, 2]), np.nanmedian(grid[-4:, :, 2])
    assert bottom < top
    assert np.nanmedian(grid[-4:, :, 1]) > 0


def test_truth_file_layout(short_log: Any, truth: dict[str, Any]) -> None:
    assert list(truth)[:8] == [
        "schema_version",
        "base_frame",
        "sensors",
        "odometry",
        "nominal",
        "trajectory_tum",
        "scenario",
        "seed",
    ]
    assert truth["schema_version"] == 1 and truth["base_frame"] == "base_link" and truth["seed"] == 7
    for name, e in truth["sensors"].items():
        assert set(e) == {
            "frame_id",
            "parent_frame",
            "translation_m",
            "rotation_rpy_rad",
            "quaternion_xyzw",
            "time_offset_s",
        }
        assert e["time_offset_s"] == 0.0
        assert e["parent_frame"] == "base_link"
        T_rpy = T_from_xyz_rpy(e["translation_m"], e["rotation_rpy_rad"])
        assert pose_error(T_rpy, truth_T(e))[1] < 1e-9
        nom = truth["nominal"][name]
        dt, dr = pose_error(truth_T(nom), truth_T(e))
        assert dt == pytest.approx(0.04, abs=1e-9)
        assert np.degrees(dr) == pytest.approx(3.0, abs=1e-6)
    od = truth["odometry"]
    assert od["model"] == "diff_drive"
    p = od["params"]
    r_nom, b_nom = 0.2413, 0.5382
    assert p["left_wheel_radius_m"] == pytest.approx(r_nom * 1.005)
    assert p["right_wheel_radius_m"] == pytest.approx(r_nom * 0.997)
    assert p["track_width_m"] == pytest.approx(b_nom * 1.01)
    eq = od["equivalent"]
    r_mean = (p["left_wheel_radius_m"] + p["right_wheel_radius_m"]) / 2
    assert eq["model"] == "twist_scale"
    assert eq["params"]["linear_scale"] == pytest.approx(r_mean / r_nom)
    assert eq["params"]["angular_scale"] == pytest.approx(r_mean / r_nom * b_nom / p["track_width_m"])
    assert truth["scenario"]["nominal_odometry"] == {
        "model": "diff_drive",
        "params": {"left_wheel_radius_m": r_nom, "right_wheel_radius_m": r_nom, "track_width_m": b_nom},
    }
    assert truth["trajectory_tum"] == "short.trajectory.tum"
    assert truth["scenario"]["world"] == "test_room" and truth["scenario"]["format"] == "mcap"


def test_tf_static_carries_the_nominal_extrinsics(
    short_log: Any, truth: dict[str, Any], messages_of: Any
) -> None:
    ((t, msg),) = messages_of(short_log.log_path, "/tf_static")
    assert t == truth["scenario"]["start_time_ns"]
    by_child = {x.child_frame_id: x for x in msg.transforms}
    for e in truth["nominal"].values():
        tr = by_child[e["frame_id"]]
        assert tr.header.frame_id == "base_link"
        got = [tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z]
        assert np.allclose(got, e["translation_m"], atol=1e-12)
        q = tr.transform.rotation
        assert np.allclose([q.x, q.y, q.z, q.w], e["quaternion_xyzw"], atol=1e-12)


def test_odometry_topics(short_log: Any, truth: dict[str, Any], trajectory: Any, messages_of: Any) -> None:
    odom = messages_of(short_log.log_path, "/odom")
    tf = messages_of(short_log.log_path, "/tf")
    js = messages_of(short_log.log_path, "/joint_states")
    assert len(odom) == len(tf) == len(js)
    stamps = np.array([t for t, _ in odom])
    assert np.all(np.diff(stamps) == 20_000_000)  # 50 Hz
    m = odom[-1][1]
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
    assert tf[-1][1].transforms[0].child_frame_id == "base_link"
    assert list(js[-1][1].name) == ["left_wheel_joint", "right_wheel_joint"]
    # the odometry is biased: it drifts from the true end pose, but only by a little
    ts, Ts = trajectory
    true_end = Ts[-1, :3, 3]
    odo_end = np.array([m.pose.pose.position.x, m.pose.pose.position.y, 0.0])
    err = np.linalg.norm(odo_end - true_end)
    assert 1e-4 < err < 0.05
    # the TUM trajectory spans the log
    assert ts[0] == stamps[0] and ts[-1] >= stamps[-1]


def test_base_link_height_moves_the_floor(
    tmp_path: Path,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    clouds_of: Any,
) -> None:
    h = 0.2413
    ov = {**light_sensors, "base_link_height_m": h}
    ov["sensors"] = {**light_sensors["sensors"], "xtion": None, "re05": None}
    s = simulate(
        small_room, "jeeves", short_motion, tmp_path / "axle", seed=3, robot_overrides=ov, duration_s=1.0
    )
    truth = load_truth(s.truth_path)
    assert truth["scenario"]["floor_z_in_base_m"] == -h
    T = truth_T(truth["sensors"]["kinect"])
    assert T[2, 3] == pytest.approx(0.85)  # mount z is above base_link, now at axle height
    c = clouds_of(s.log_path)[0]
    p = transform_points(T, c.xyz[np.isfinite(c.xyz[:, 0])])
    near_floor = p[:, 2] < -h + 0.1
    assert near_floor.sum() > 100
    assert np.median(p[near_floor, 2]) == pytest.approx(-h, abs=0.005)


def test_truth_reads_as_a_calibration(short_log: Any, truth: dict[str, Any]) -> None:
    """The project's calibration reader (used by `compare`) accepts the truth file."""
    try:
        from calibtool.result import load_calibration
    except ImportError:
        pytest.skip("calibtool.result is not available yet")
    cal = load_calibration(short_log.truth_path)
    assert set(cal.sensors) == set(truth["sensors"]) and cal.nominal is not None
    for name, e in truth["sensors"].items():
        assert pose_error(cal.sensors[name].T_base_sensor, truth_T(e))[0] < 1e-12
        assert pose_error(cal.nominal[name].T_base_sensor, truth_T(truth["nominal"][name]))[0] < 1e-12
        assert cal.sensors[name].frame_id == e["frame_id"]
    assert cal.odometry is not None and cal.odometry.model == "diff_drive"
    assert cal.odometry_equivalent is not None and cal.odometry_equivalent.model == "twist_scale"
    assert cal.trajectory_tum == truth["trajectory_tum"] and cal.seed == 7
