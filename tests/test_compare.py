"""compare: per-parameter errors and 3-sigma flags on hand-made files, wrapping, odometry, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from calibtool.errors import CalibtoolError
from calibtool.geometry import T_from_xyz_rpy
from calibtool.pipeline.compare import COLUMNS, compare

SIGMA = {"x": 0.002, "y": 0.0005, "z": 0.01, "roll": 0.001, "pitch": 0.001, "yaw": 0.005}


def _sensor(t: list[float], rpy: list[float], frame: str = "velodyne", **extra: object) -> dict:
    return {
        "frame_id": frame,
        "parent_frame": "base_link",
        "translation_m": t,
        "rotation_rpy_rad": rpy,
        **extra,
    }


def _result_json(path: Path, sensors: dict, odometry: dict | None = None) -> Path:
    for s in sensors.values():
        s.setdefault("type", "lidar")
    data = {
        "schema_version": 1,
        "status": "ok",
        "base_frame": "base_link",
        "sensors": sensors,
        "odometry": odometry,
    }
    path.write_text(json.dumps(data))
    return path


def _truth_yaml(path: Path, sensors: dict, odometry: dict | None = None) -> Path:
    data = {"schema_version": 1, "base_frame": "base_link", "sensors": sensors}
    if odometry is not None:
        data["odometry"] = odometry
    path.write_text(yaml.safe_dump(data))
    return path


def _by_label(cmp) -> dict:
    return {p.label: p for p in cmp.params}


def test_errors_and_three_sigma_flags(tmp_path: Path) -> None:
    est = _sensor([0.305, -0.002, 0.8], [0.001, 0.0, 0.71], sigma=SIGMA, observable={"z": "unobservable"})
    res = _result_json(tmp_path / "result.json", {"lidar": est})
    truth = _truth_yaml(tmp_path / "log.truth.yaml", {"lidar": _sensor([0.3, 0.0, 0.8], [0.0, 0.0, 0.7])})

    cmp = compare(res, truth)
    p = _by_label(cmp)
    assert [q.label for q in cmp.params] == [f"lidar.{n}" for n in SIGMA]
    assert p["lidar.x"].error == pytest.approx(0.005, abs=1e-12)
    assert p["lidar.x"].within_3sigma is True  # 5 mm <= 6 mm
    assert p["lidar.y"].error == pytest.approx(-0.002, abs=1e-12)
    assert p["lidar.y"].within_3sigma is False  # 2 mm > 1.5 mm
    assert p["lidar.yaw"].error == pytest.approx(0.01, abs=1e-9)
    assert p["lidar.yaw"].within_3sigma is True and p["lidar.z"].observable == "unobservable"
    assert p["lidar.roll"].error == pytest.approx(0.001, abs=1e-9) and p["lidar.roll"].within_3sigma

    (sensor,) = cmp.sensors
    assert sensor.translation_error_m == pytest.approx(math.hypot(0.005, 0.002), abs=1e-12)
    R_true, R_est = (Rotation.from_euler("xyz", r) for r in ([0, 0, 0.7], [0.001, 0, 0.71]))
    assert sensor.rotation_error_rad == pytest.approx((R_true.inv() * R_est).magnitude(), abs=1e-12)

    summary = cmp.summary()
    assert summary["all_within_3sigma"] is False and summary["n_outside_3sigma"] == 1
    assert summary["worst_in_sigma"]["parameter"] == "lidar.y"
    row = dict(zip(COLUMNS, cmp.rows()[1], strict=True))
    assert row == {
        "parameter": "lidar.y",
        "estimate": "-2.0000 mm",
        "truth": "0.0000 mm",
        "error": "-2.0000 mm",
        "sigma": "0.5000 mm",
        "|error| <= 3 sigma": "NO",
        "verdict": "-",
    }
    assert dict(zip(COLUMNS, cmp.rows()[5], strict=True))["error"] == "0.5730 deg"
    assert "1 of 6 outside 3 sigma" in cmp.pretty_str()
    json.dumps(cmp.to_dict(), allow_nan=False)


def test_angles_wrap_across_pi(tmp_path: Path) -> None:
    res = _result_json(tmp_path / "r.json", {"cam": _sensor([0, 0, 1], [0, 0, -math.pi + 0.01], sigma=SIGMA)})
    truth = _truth_yaml(tmp_path / "t.yaml", {"cam": _sensor([0, 0, 1], [0, 0, math.pi - 0.01])})
    cmp = compare(res, truth)
    yaw = _by_label(cmp)["cam.yaw"]
    assert yaw.error == pytest.approx(0.02, abs=1e-9)
    assert yaw.within_3sigma is False  # 0.02 > 3 * 0.005
    assert cmp.sensors[0].rotation_error_rad == pytest.approx(0.02, abs=1e-9)


def test_odometry_through_the_truth_equivalent(tmp_path: Path) -> None:
    odom = {
        "model": "twist_scale",
        "params": {"linear_scale": 1.01, "angular_scale": 0.97},
        "sigma": {"linear_scale": 0.001, "angular_scale": 0.004},
    }
    res = _result_json(tmp_path / "r.json", {"lidar": _sensor([0, 0, 1], [0, 0, 0])}, odom)
    truth_odom = {
        "model": "diff_drive",
        "params": {"left_wheel_radius_m": 0.2, "right_wheel_radius_m": 0.2, "track_width_m": 0.5},
        "equivalent": {"model": "twist_scale", "params": {"linear_scale": 1.0, "angular_scale": 0.98}},
    }
    truth = _truth_yaml(tmp_path / "t.yaml", {"lidar": _sensor([0, 0, 1], [0, 0, 0])}, truth_odom)
    cmp = compare(res, truth)
    p = _by_label(cmp)
    assert cmp.odometry_model == "twist_scale"
    assert p["odometry.linear_scale"].truth == 1.0 and p["odometry.linear_scale"].within_3sigma is False
    assert p["odometry.angular_scale"].error == pytest.approx(-0.01)
    assert p["odometry.angular_scale"].within_3sigma is True  # 0.01 <= 3 * 0.004
    assert any("equivalent" in n for n in cmp.notes)


def test_odometry_same_model_and_no_equivalent(tmp_path: Path) -> None:
    odom = {
        "model": "diff_drive",
        "params": {"left_wheel_radius_m": 0.201, "right_wheel_radius_m": 0.2, "track_width_m": 0.5},
    }
    res = _result_json(tmp_path / "r.json", {"lidar": _sensor([0, 0, 1], [0, 0, 0])}, odom)
    same = {
        "model": "diff_drive",
        "params": {"left_wheel_radius_m": 0.2, "right_wheel_radius_m": 0.2, "track_width_m": 0.5},
    }
    truth = _truth_yaml(tmp_path / "t.yaml", {"lidar": _sensor([0, 0, 1], [0, 0, 0])}, same)
    left = _by_label(compare(res, truth))["odometry.left_wheel_radius_m"]
    assert left.error == pytest.approx(0.001) and left.unit == "m" and left.sigma is None
    other = {"model": "twist_scale", "params": {"linear_scale": 1.0, "angular_scale": 1.0}}
    truth2 = _truth_yaml(tmp_path / "t2.yaml", {"lidar": _sensor([0, 0, 1], [0, 0, 0])}, other)
    cmp = compare(res, truth2)
    assert cmp.odometry_model is None and not any(p.owner == "odometry" for p in cmp.params)
    assert any("no equivalent in diff_drive" in n for n in cmp.notes)


def test_sensors_in_one_file_only_are_listed(tmp_path: Path) -> None:
    res = _result_json(
        tmp_path / "r.json",
        {"lidar": _sensor([0, 0, 1], [0, 0, 0]), "kinect": _sensor([0, 0, 1], [0, 0, 0], "k")},
    )
    truth = _truth_yaml(
        tmp_path / "t.yaml",
        {"lidar": _sensor([0, 0, 1], [0, 0, 0]), "camera": _sensor([0, 0, 1], [0, 0, 0], "c")},
    )
    cmp = compare(res, truth)
    assert cmp.only_in_result == ("kinect",) and cmp.only_in_truth == ("camera",)
    assert {p.owner for p in cmp.params} == {"lidar"}
    assert "only in" in cmp.pretty_str()
    lonely = _truth_yaml(tmp_path / "t3.yaml", {"camera": _sensor([0, 0, 1], [0, 0, 0], "c")})
    with pytest.raises(CalibtoolError, match=r"no sensor in common: .* has \['kinect', 'lidar'\]"):
        compare(res, lonely)


def test_calibration_yaml_and_run_dir_as_result(tmp_path: Path) -> None:
    est = {
        "lidar": _sensor([0.31, 0, 1], [0, 0, 0.1], quaternion_xyzw=[0, 0, math.sin(0.05), math.cos(0.05)])
    }
    cal = _truth_yaml(tmp_path / "calibration.yaml", est)
    truth = _truth_yaml(tmp_path / "t.truth.yaml", {"lidar": _sensor([0.3, 0, 1], [0, 0, 0.1])})
    cmp = compare(cal, truth)
    assert cmp.summary()["all_within_3sigma"] is None and cmp.params[0].within_3sigma is None
    assert cmp.params[0].error == pytest.approx(0.01)
    run = tmp_path / "run"
    run.mkdir()
    _result_json(run / "result.json", {"lidar": _sensor([0.3, 0, 1], [0, 0, 0.1], sigma=SIGMA)})
    assert compare(run, truth).summary()["all_within_3sigma"] is True


def test_to_dict_is_plain_si_data(tmp_path: Path) -> None:
    T = T_from_xyz_rpy([0.1, 0.2, 0.3], [0.1, -0.2, 0.3])
    res = _result_json(tmp_path / "r.json", {"lidar": {"frame_id": "velodyne", "T_base_sensor": T.tolist()}})
    truth = _truth_yaml(tmp_path / "t.yaml", {"lidar": _sensor([0.1, 0.2, 0.3], [0.1, -0.2, 0.3])})
    d = json.loads(json.dumps(compare(res, truth).to_dict(), allow_nan=False))
    assert [p["parameter"] for p in d["parameters"]][:2] == ["lidar.x", "lidar.y"]
    assert np.allclose([p["error"] for p in d["parameters"]], 0.0, atol=1e-12)
    assert d["summary"]["max_translation_error_m"] < 1e-12 and d["only_in_truth"] == []


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (
            "sensors:\n  lidar: {frame_id: v, rotation_rpy_rad: [0, 0, 0]}\n",
            r"'sensors\.lidar\.translation_m' must be present",
        ),
        (
            "sensors: {lidar: {frame_id: v, translation_m: [0, 0], rotation_rpy_rad: [0, 0, 0]}}\n",
            r"3 finite numbers",
        ),
        ("sensors: [unclosed\n", r"not valid YAML"),
        ("just a string\n", r"'<top level>' must be a mapping"),
    ],
)
def test_malformed_truth_is_a_one_line_error(tmp_path: Path, content: str, match: str) -> None:
    res = _result_json(tmp_path / "r.json", {"lidar": _sensor([0, 0, 1], [0, 0, 0])})
    truth = tmp_path / "bad.truth.yaml"
    truth.write_text(content)
    with pytest.raises(CalibtoolError, match=match) as info:
        compare(res, truth)
    assert "\n" not in str(info.value)


def test_missing_and_unknown_files(tmp_path: Path) -> None:
    res = _result_json(tmp_path / "r.json", {"lidar": _sensor([0, 0, 1], [0, 0, 0])})
    with pytest.raises(CalibtoolError, match=r"truth file .*nope\.yaml not found"):
        compare(res, tmp_path / "nope.yaml")
    (tmp_path / "t.txt").write_text("x")
    with pytest.raises(CalibtoolError, match=r"suffix '\.txt'"):
        compare(res, tmp_path / "t.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CalibtoolError, match=r"has no result\.json or calibration\.yaml"):
        compare(tmp_path / "empty", res)


def test_a_written_run_against_its_own_calibration_yaml(tmp_path: Path) -> None:
    from calibtool.geometry import T_from_vec6
    from calibtool.report import write_run_dir
    from calibtool.result import CalibrationResult, OdometryEstimate, SensorEstimate

    T = T_from_vec6([0.1, -0.2, 0.3, 0.4, -0.5, 3.0])
    sensor = SensorEstimate("lidar", "velodyne", "base_link", "/points", "lidar", T, np.eye(6) * 1e-6, {}, T)
    odom = OdometryEstimate("twist_scale", {"linear_scale": 1.01, "angular_scale": 0.99}, np.eye(2) * 1e-6)
    run = write_run_dir(
        CalibrationResult("ok", "base_link", {"lidar": sensor}, odom), tmp_path / "run", html=False
    )
    cmp = compare(run, run / "calibration.yaml")
    assert [p.label for p in cmp.params][-2:] == ["odometry.linear_scale", "odometry.angular_scale"]
    assert max(abs(p.error) for p in cmp.params) < 1e-12
    assert cmp.summary()["all_within_3sigma"] is True and cmp.notes == ()
