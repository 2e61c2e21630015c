"""result.json: exact round trip, strict JSON, derived fields, malformed input."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from calibtool.errors import CalibtoolError
from calibtool.geometry import T_from_xyz_quat, T_from_xyz_rpy
from calibtool.result import (
    CalibrationResult,
    Observability,
    ResultStatus,
    SensorEstimate,
    dumps_json,
    load_result,
    result_summary_text,
    result_to_json_dict,
)


def _strict_loads(text: str) -> object:
    def reject(token: str) -> None:
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=reject)


def test_round_trip_is_exact(result: CalibrationResult, tmp_path: Path) -> None:
    data = result_to_json_dict(result)
    path = tmp_path / "result.json"
    path.write_text(dumps_json(data))
    assert _strict_loads(path.read_text()) == data
    back = load_result(path)
    assert result_to_json_dict(back) == data
    for name, s in result.sensors.items():
        assert np.array_equal(back.sensors[name].T_base_sensor, s.T_base_sensor)
        assert np.array_equal(back.sensors[name].covariance, s.covariance)
        assert np.array_equal(back.sensors[name].T_base_sensor_initial, s.T_base_sensor_initial)
    assert back.odometry == result.odometry
    assert back.status is ResultStatus.DEGENERATE
    assert back.sensors["lidar"].observable["z"] is Observability.UNOBSERVABLE
    assert back.convergence == result.convergence
    assert back.provenance == result.provenance and back.effective_config == result.effective_config


def test_layout_matches_formats_doc(result: CalibrationResult) -> None:
    data = result_to_json_dict(result)
    assert data["schema_version"] == 1
    assert set(data) >= {
        "status",
        "base_frame",
        "sensors",
        "odometry",
        "unobservable_directions",
        "notes",
        "floor",
        "data_sigma",
        "rejections",
        "map_consistency",
        "timing_s",
        "convergence",
        "provenance",
    }
    lidar = data["sensors"]["lidar"]
    assert set(lidar) >= {
        "frame_id",
        "parent_frame",
        "topic",
        "type",
        "translation_m",
        "rotation_rpy_rad",
        "quaternion_xyzw",
        "covariance",
        "sigma",
        "observable",
        "initial",
    }
    s = result.sensors["lidar"]
    assert np.allclose(
        T_from_xyz_rpy(lidar["translation_m"], lidar["rotation_rpy_rad"]), s.T_base_sensor, atol=1e-12
    )
    assert np.allclose(
        T_from_xyz_quat(lidar["translation_m"], lidar["quaternion_xyzw"]), s.T_base_sensor, atol=1e-12
    )
    assert lidar["sigma"]["yaw"] == pytest.approx(np.sqrt(s.covariance[5, 5]), rel=1e-15)
    assert lidar["initial"]["translation_m"] == [0.3, 0.0, 0.8]
    odom = data["odometry"]
    assert odom["sigma"]["angular_scale"] == pytest.approx(np.sqrt(result.odometry.covariance[1, 1]))
    assert odom["observable"] == {"linear_scale": "observable", "angular_scale": "observable"}


def test_non_finite_free_form_values_become_null(result: CalibrationResult) -> None:
    bad = CalibrationResult(
        status="failed",
        base_frame="base_link",
        sensors=dict(result.sensors),
        convergence=[{"iteration": 0, "cost": float("nan")}],
        timing_s={"total": np.float64(1.5)},
    )
    data = _strict_loads(dumps_json(result_to_json_dict(bad)))
    assert data["convergence"] == [{"iteration": 0, "cost": None}]
    assert data["timing_s"] == {"total": 1.5}


def test_records_are_immutable(result: CalibrationResult) -> None:
    s = result.sensors["lidar"]
    with pytest.raises(ValueError, match="read-only"):
        s.T_base_sensor[0, 3] = 1.0
    with pytest.raises(AttributeError):
        s.name = "other"  # type: ignore[misc]


def test_non_rigid_transform_is_rejected(result: CalibrationResult) -> None:
    s = result.sensors["lidar"]
    T = s.T_base_sensor.copy()
    T[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="rigid"):
        SensorEstimate(
            s.name, s.frame_id, s.parent_frame, s.topic, s.type, T, None, {}, s.T_base_sensor_initial
        )


def test_hand_written_minimal_result_reads(tmp_path: Path) -> None:
    """Without the 4x4 matrices, poses come from the quaternion and covariances from sigma."""
    data = {
        "schema_version": 1,
        "status": "ok",
        "base_frame": "base_link",
        "sensors": {
            "lidar": {
                "frame_id": "velodyne",
                "type": "lidar",
                "translation_m": [1, 2, 3],
                "quaternion_xyzw": [0, 0, 0, 1],
                "sigma": {"x": 0.1, "y": 0.1, "z": 0.1, "roll": 0.2, "pitch": 0.2, "yaw": 0.3},
            }
        },
    }
    (tmp_path / "result.json").write_text(json.dumps(data))
    r = load_result(tmp_path)
    s = r.sensors["lidar"]
    assert np.array_equal(s.translation_m, [1.0, 2.0, 3.0])
    assert np.allclose(s.covariance, np.diag([0.01, 0.01, 0.01, 0.04, 0.04, 0.09]))
    assert np.array_equal(s.T_base_sensor_initial, s.T_base_sensor)
    assert r.odometry is None and s.parent_frame == "base_link"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("schema_version"), r"'schema_version' must be present"),
        (lambda d: d.update(schema_version=2), r"'schema_version' must be 1"),
        (lambda d: d.update(status="great"), r"'status' must be one of ok, degenerate, failed"),
        (lambda d: d["sensors"]["lidar"].pop("frame_id"), r"'sensors\.lidar\.frame_id' must be present"),
        (
            lambda d: d["sensors"]["lidar"].update(type="radar"),
            r"'sensors\.lidar\.type' must be one of lidar",
        ),
        (
            lambda d: d["sensors"]["lidar"].update(covariance=[[1.0]]),
            r"'sensors\.lidar\.covariance' must be 6x6",
        ),
        (lambda d: d["sensors"]["lidar"]["observable"].update(x="maybe"), r"'sensors\.lidar' is invalid"),
        (lambda d: d["odometry"]["params"].update(linear_scale="big"), r"odometry\.params\.linear_scale"),
        (lambda d: d.update(sensors=[]), r"'sensors' must be a mapping"),
    ],
)
def test_malformed_result_json(result: CalibrationResult, tmp_path: Path, edit, match: str) -> None:
    data = copy.deepcopy(result_to_json_dict(result))
    edit(data)
    path = tmp_path / "result.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibtoolError, match=match) as info:
        load_result(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_not_json_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "result.json"
    path.write_text("{ not json")
    with pytest.raises(CalibtoolError, match="is not valid JSON"):
        load_result(path)
    with pytest.raises(CalibtoolError, match="not found"):
        load_result(tmp_path / "missing.json")


def test_summary_text_lists_every_parameter(result: CalibrationResult) -> None:
    text = result_summary_text(result)
    assert "status: degenerate" in text and "z of lidar" in text
    assert len([ln for ln in text.splitlines() if ln.startswith(("lidar.", "kinect.", "odometry."))]) == 14
    assert "850.000 mm" in text


def test_map_consistency_round_trips_and_older_files_without_it_read(
    result: CalibrationResult, tmp_path: Path
) -> None:
    from dataclasses import replace

    from calibtool.result import MapConsistency

    empty = MapConsistency(float("nan"), float("nan"), float("nan"), float("nan"), 0)
    r = replace(result, map_consistency={**result.map_consistency, "kinect": empty})
    data = _strict_loads(dumps_json(result_to_json_dict(r)))
    assert data["map_consistency"]["lidar"] == {
        "before_median_m": 0.0412,
        "after_median_m": 0.0123456789,
        "before_p90_m": 0.118,
        "after_p90_m": 0.0311,
        "n_points": 3987,
    }
    assert data["map_consistency"]["kinect"]["after_p90_m"] is None  # nothing measured: null
    path = tmp_path / "result.json"
    path.write_text(json.dumps(data))
    back = load_result(path)
    assert back.map_consistency["lidar"] == result.map_consistency["lidar"]
    assert back.map_consistency["kinect"].n_points == 0 and np.isnan(
        back.map_consistency["kinect"].after_median_m
    )
    del data["map_consistency"]  # a result.json of an earlier version
    path.write_text(json.dumps(data))
    old = load_result(path)
    assert old.map_consistency == {} and old.sensors.keys() == result.sensors.keys()
    assert result_to_json_dict(old)["map_consistency"] == {}


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda m: m.update(n_points=-1), r"'map_consistency\.lidar\.n_points' must be a count >= 0"),
        (lambda m: m.update(n_points=2.5), r"'map_consistency\.lidar\.n_points' must be a count"),
        (
            lambda m: m.update(after_median_m="small"),
            r"'map_consistency\.lidar\.after_median_m' must be a finite",
        ),
        (lambda m: m.update(before_p90_m=None), r"'map_consistency\.lidar\.before_p90_m' must be a finite"),
        (lambda m: m.update(before_p90_m=-0.1), r"'map_consistency\.lidar\.before_p90_m' must be a distance"),
        (lambda m: m.pop("after_p90_m"), r"'map_consistency\.lidar\.after_p90_m' must be present"),
    ],
)
def test_malformed_map_consistency(result: CalibrationResult, tmp_path: Path, edit, match: str) -> None:
    data = copy.deepcopy(result_to_json_dict(result))
    edit(data["map_consistency"]["lidar"])
    path = tmp_path / "result.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibtoolError, match=match) as info:
        load_result(path)
    assert "\n" not in str(info.value)
