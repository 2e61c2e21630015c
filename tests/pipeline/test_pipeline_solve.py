"""End-to-end solve on the committed sample logs: accuracy, honest sigmas, degenerate data, bad input."""

import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from verdicts import ODOMETRY_SCALES, assert_only_weak

from calibtool.config import config_from_dict
from calibtool.errors import CalibtoolError, LogError
from calibtool.geometry import T_from_vec6, pose_error, vec6_from_T
from calibtool.pipeline.compare import compare
from calibtool.pipeline.discover import guess_sensor_type
from calibtool.pipeline.solve import remeasure_config, solve_logs, time_offsets_to_remeasure
from calibtool.report import write_run_dir
from calibtool.result import load_calibration

ROOT = Path(__file__).resolve().parents[2]
FIG8 = ROOT / "sample_logs" / "jeeves_room_fig8"
STRAIGHT = ROOT / "sample_logs" / "jeeves_room_straight"
BAGS = ROOT.parent / "shared" / "data" / "bags"
TOPICS = {
    "re05": ("/re05/points", "lidar"),
    "kinect": ("/kinect/depth/points", "rgbd"),
    "xtion": ("/xtion/depth/points", "rgbd"),
}


@pytest.fixture(scope="module")
def fig8_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig8") / "run"
    result = solve_logs([FIG8], config_from_dict({}))
    write_run_dir(result, out)
    return result, out


def test_zero_config_finds_the_three_sensors_and_their_types(fig8_run):
    result, _ = fig8_run
    assert {n: (s.topic, s.type.value) for n, s in result.sensors.items()} == TOPICS
    assert result.base_frame == "base_link"


def test_fig8_recovers_every_extrinsic_within_tolerance_and_3_sigma(fig8_run):
    result, out = fig8_run
    assert_only_weak(result, ())  # 35 s determine every parameter within its tolerance: ok
    truth = load_calibration(f"{FIG8}.truth.yaml")
    for name, s in result.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        lim_t, lim_r = (0.005, np.radians(0.2)) if s.type.value == "lidar" else (0.01, np.radians(0.2))
        assert dt < lim_t and dr < lim_r, (name, dt, np.degrees(dr))
    cmp = compare(out, f"{FIG8}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()


def test_fig8_states_the_floor_assumption_and_finds_no_clock_offset(fig8_run):
    result, out = fig8_run
    assert result.floor is not None and result.floor.source == "assumed"
    assert "assuming base_link lies on it" in result.floor.statement
    assert "assuming base_link lies on it" in (out / "report.html").read_text()
    for name, s in result.sensors.items():
        assert abs(s.time_offset_s) < 3 * s.sigma["time_offset_s"] and abs(s.time_offset_s) < 0.003, name


def test_fig8_odometry_scales_within_0_2_percent(fig8_run):
    result, _ = fig8_run
    eq = load_calibration(f"{FIG8}.truth.yaml").odometry_in("twist_scale")
    assert result.odometry is not None and eq is not None
    for k in ("linear_scale", "angular_scale"):
        assert abs(result.odometry.params[k] - eq.params[k]) < 0.002, k


def test_solve_improves_on_the_hand_measured_guess(fig8_run):
    result, _ = fig8_run
    truth = load_calibration(f"{FIG8}.truth.yaml")
    for name, s in result.sensors.items():
        before = pose_error(s.T_base_sensor_initial, truth.sensors[name].T_base_sensor)
        after = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        assert after[0] < before[0] / 4 and after[1] < before[1] / 4, name


def test_the_map_agrees_with_itself_better_after_calibration(fig8_run):
    """From the log's guess (off the truth) on wheel odometry to the solution on the optimized
    trajectory, each sensor's scan-to-map residual falls; result.json carries it."""
    import json

    result, out = fig8_run
    assert set(result.map_consistency) == set(TOPICS)
    for name, m in result.map_consistency.items():
        assert m.n_points > 1000, name
        assert m.after_median_m < 0.8 * m.before_median_m, (name, m)
        assert m.after_p90_m < 0.8 * m.before_p90_m, (name, m)
    written = json.loads((out / "result.json").read_text())["map_consistency"]
    assert written["re05"]["n_points"] == result.map_consistency["re05"].n_points
    data = result.report_data
    assert data is not None
    for name, times in data.map_times_s.items():  # a keyframe time for every map point, from ~0 s on
        assert len(times) == len(data.map_before[name]) == len(data.map_after[name])
        assert 0.0 <= times.min() < 5.0 and np.all(np.diff(times) >= 0)


def test_run_directory_has_every_output(fig8_run):
    _, out = fig8_run
    names = {p.name for p in out.iterdir()}
    assert {
        "result.json",
        "calibration.yaml",
        "sensors.urdf.xacro",
        "static_transforms.launch.py",
        "config.yaml",
        "report.html",
    } <= names
    assert any(n.endswith("_optimized.tum") for n in names)


def test_straight_line_is_degenerate_and_never_confidently_wrong():
    result = solve_logs([STRAIGHT], config_from_dict({}))
    assert result.status.value == "degenerate"
    truth = load_calibration(f"{STRAIGHT}.truth.yaml")
    flagged = [
        (n, k) for n, s in result.sensors.items() for k, v in s.observable.items() if v.value != "observable"
    ]
    assert any(k in ("x", "y") for _, k in flagged)
    for name, s in result.sensors.items():
        err = vec6_from_T(s.T_base_sensor) - vec6_from_T(truth.sensors[name].T_base_sensor)
        for k, param in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
            if s.observable[param].value == "observable":
                assert abs(err[k]) <= 3 * s.sigma[param] + 1e-9, (name, param, err[k], s.sigma[param])
        for param in ("z", "roll", "pitch"):  # the floor plane gives these on any motion
            assert s.observable[param].value == "observable", (name, param)


def _perturbed_config(seed: int, dt_m: float, dr_rad: float) -> dict:
    rng = np.random.default_rng(seed)
    truth = load_calibration(f"{FIG8}.truth.yaml")
    sensors = []
    for name, (topic, kind) in TOPICS.items():
        ex = truth.sensors[name]
        u, w = rng.normal(size=3), rng.normal(size=3)
        from scipy.spatial.transform import Rotation

        T = ex.T_base_sensor.copy()
        T[:3, 3] += dt_m * u / np.linalg.norm(u)
        T[:3, :3] = Rotation.from_rotvec(dr_rad * w / np.linalg.norm(w)).as_matrix() @ T[:3, :3]
        v = vec6_from_T(T)
        sensors.append(
            {
                "name": name,
                "topic": topic,
                "type": kind,
                "frame_id": ex.frame_id,
                "initial_guess": {
                    "source": "given",
                    "translation_m": v[:3].tolist(),
                    "rotation_rpy_rad": v[3:].tolist(),
                },
            }
        )
    return {"sensors": sensors}


@pytest.mark.slow
def test_converges_from_20_cm_and_10_degrees_off():
    """From a poor guess: measured again from the first solution, then within 5 mm / 0.1 deg and 3 sigma."""
    cfg = config_from_dict(_perturbed_config(7, 0.20, np.radians(10.0)))
    result = solve_logs([FIG8], cfg)
    truth = load_calibration(f"{FIG8}.truth.yaml")
    for name, s in result.sensors.items():
        start = pose_error(s.T_base_sensor_initial, truth.sensors[name].T_base_sensor)
        assert start[0] > 0.19 and start[1] > np.radians(9.9)
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        assert dt < 0.005 and dr < np.radians(0.1), (name, dt, np.degrees(dr))
    # every sensor was measured again from the first solution (its guess was > 10 cm / 5 deg off),
    # after which the sigmas cover the errors again
    again = [n for n in result.notes if "measured again from the solution" in n]
    assert sorted(n.split(":")[0] for n in again) == sorted(TOPICS)
    out = Path(tempfile.mkdtemp()) / "run"
    write_run_dir(result, out)
    cmp = compare(out, f"{FIG8}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()


@pytest.mark.slow
def test_a_robot_with_rgbd_sensors_only_still_calibrates():
    """No LiDAR: planes shared by the two depth cameras and the floor carry the calibration."""
    sensors = [{"name": n, "topic": t, "type": k} for n, (t, k) in TOPICS.items() if k == "rgbd"]
    result = solve_logs([FIG8], config_from_dict({"sensors": sensors}))
    assert set(result.sensors) == {"kinect", "xtion"}
    assert_only_weak(result, ODOMETRY_SCALES)
    truth = load_calibration(f"{FIG8}.truth.yaml")
    for name, s in result.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        assert dt < 0.01 and dr < np.radians(0.2), (name, dt, np.degrees(dr))
        assert {v.value for v in s.observable.values()} == {"observable"}


def test_a_wrong_sensor_topic_is_named_with_the_alternatives():
    cfg = config_from_dict({"sensors": [{"name": "velodyne", "topic": "/velodyne_points", "type": "lidar"}]})
    with pytest.raises(LogError, match=r"/velodyne_points not in .*PointCloud2 topics there: .*/re05/points"):
        solve_logs([STRAIGHT], cfg)


def test_a_log_without_odometry_or_clouds_is_refused():
    bag = BAGS / "ros_numpy__test.bag"
    if not bag.is_file():
        pytest.skip(f"third-party bag not found at {bag}")
    with pytest.raises(LogError, match="no nav_msgs/Odometry topic"):
        solve_logs([bag], config_from_dict({}))


def test_missing_log_is_refused(tmp_path):
    with pytest.raises(CalibtoolError, match="not found"):
        solve_logs([tmp_path / "nope.mcap"], config_from_dict({}))


def test_sensor_type_guess():
    from calibtool.model import PointCloud

    rng = np.random.default_rng(0)
    az = rng.uniform(-np.pi, np.pi, 2000)
    ring = np.stack([np.cos(az), np.sin(az), 0.1 * rng.normal(size=2000)], 1).astype(np.float32) * 5
    cone = np.stack([rng.uniform(-0.6, 0.6, 2000), rng.uniform(-0.5, 0.5, 2000), np.ones(2000)], 1).astype(
        np.float32
    )
    for pts, kind in ((ring, "lidar"), (cone * 2, "rgbd")):
        cloud = PointCloud("/p", "f", 0, pts, None, None, 1, len(pts), len(pts))
        assert guess_sensor_type(cloud).value == kind
    assert T_from_vec6(np.zeros(6)).shape == (4, 4)


def test_sensors_measured_again_are_deskewed_through_their_solution_when_its_rotation_is_determined():
    from types import SimpleNamespace

    from calibtool.pipeline.solve import deskew_extrinsics

    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    observable = dict.fromkeys(("x", "y", "z", "roll", "pitch", "yaw"), "observable")
    out = SimpleNamespace(
        sensors={
            "lidar": SimpleNamespace(T_base_sensor=T, observability=observable),
            "cam": SimpleNamespace(T_base_sensor=T, observability={**observable, "yaw": "unobservable"}),
        }
    )
    chosen = deskew_extrinsics(out, config_from_dict({}))  # type: ignore[arg-type]
    assert list(chosen) == ["lidar"] and np.array_equal(chosen["lidar"], T)
    off = config_from_dict({"frontend": {"reseed": {"deskew_with_wheels": False}}})
    assert deskew_extrinsics(out, off) == {}  # type: ignore[arg-type]


def test_a_weakly_determined_clock_offset_far_from_its_measurement_is_measured_again() -> None:
    """The front end measured far from a sensor's offset widens the offset's sigma a little (a log
    with offsets of 126-177 ms came out `weak` at 2.1 ms, 42 ms short): it is measured again when
    the solve puts it beyond two sigmas and the threshold; not when its sigma covers the move, nor
    when the data determine it only to several tolerances or not at all."""

    def est(offset_s: float, sigma_s: float, verdict: str) -> SimpleNamespace:
        return SimpleNamespace(
            time_offset_s=offset_s, sigma={"time_offset_s": sigma_s}, observability={"time_offset_s": verdict}
        )

    first = SimpleNamespace(sensors={n: SimpleNamespace(time_shift_s=0.01) for n in "abcdef"})
    out = SimpleNamespace(
        sensors={
            "a": est(0.167, 0.0021, "observable"),
            "b": est(0.167, 0.0021, "weak"),
            "c": est(0.030, 0.020, "weak"),  # within two of its sigmas
            "d": est(0.167, 0.2, "unobservable"),
            "e": est(0.001, 0.0002, "observable"),  # within the threshold (2 ms)
            "f": est(-0.191, 0.010, "weak"),  # known to 5 tolerances only (the real log's)
        }
    )
    shifts = time_offsets_to_remeasure(first, out, config_from_dict({}))  # type: ignore[arg-type]
    assert shifts == pytest.approx({"a": 0.177, "b": 0.177})


def test_a_log_measured_again_takes_its_keyframes_more_densely() -> None:
    cfg = config_from_dict({"frontend": {"reseed": {"keyframe_density": 2.0}}})
    again = remeasure_config(cfg)
    kf, kf_again = cfg.frontend.keyframes, again.frontend.keyframes
    assert kf_again.min_translation_m == pytest.approx(kf.min_translation_m / 2.0)
    assert kf_again.min_rotation_rad == pytest.approx(kf.min_rotation_rad / 2.0)
    assert kf_again.max_interval_s == kf.max_interval_s
    assert again.frontend.reseed == cfg.frontend.reseed and again.solver == cfg.solver
    assert cfg.frontend.keyframes.min_translation_m == 0.15  # the config itself is not changed
    plain = config_from_dict({"frontend": {"reseed": {"keyframe_density": 1.0}}})
    assert remeasure_config(plain) is plain
    with pytest.raises(CalibtoolError):
        config_from_dict({"frontend": {"reseed": {"keyframe_density": 0.5}}})
