"""calibration.yaml and LOG.truth.yaml: what solve writes loads back; truth extras; malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calibtool.errors import CalibtoolError
from calibtool.geometry import T_from_xyz_rpy
from calibtool.model import Extrinsic
from calibtool.report.deploy import plan_deployment
from calibtool.result import (
    Calibration,
    CalibrationResult,
    OdometryParams,
    calibration_from_dict,
    calibration_to_yaml_dict,
    dumps_yaml,
    load_calibration,
)


def test_written_calibration_loads_back_equal(written: tuple[CalibrationResult, Path]) -> None:
    """What calibration.yaml holds is the deployable plan (lidar z, unobservable, at its initial guess)."""
    result, run = written
    deployed = plan_deployment(result).result
    assert deployed is not None
    cal = load_calibration(run / "calibration.yaml")
    assert cal.base_frame == "base_link"
    assert list(cal.sensors) == list(result.sensors)
    for name, s in deployed.sensors.items():
        e = cal.sensors[name]
        assert (e.frame_id, e.parent_frame) == (s.frame_id, s.parent_frame)
        assert np.allclose(e.T_base_sensor, s.T_base_sensor, rtol=0, atol=1e-12)
    assert cal.odometry == OdometryParams("twist_scale", {"linear_scale": 1.0123, "angular_scale": 0.9876})
    raw = yaml.safe_load((run / "calibration.yaml").read_text())
    assert raw["schema_version"] == 1
    assert raw["sensors"]["lidar"]["translation_m"] == [0.31234567891, -0.0123, 0.8]
    assert raw["sensors"]["lidar"]["held_at_initial_guess"] == ["z"]


def _truth() -> Calibration:
    lidar = Extrinsic("lidar", "base_link", "velodyne", T_from_xyz_rpy([0.3, 0.0, 0.8], [0.0, 0.01, 0.7]))
    nominal = Extrinsic("lidar", "base_link", "velodyne", T_from_xyz_rpy([0.3, 0.0, 0.8], [0.0, 0.0, 0.68]))
    return Calibration(
        base_frame="base_link",
        sensors={"lidar": lidar},
        odometry=OdometryParams(
            "diff_drive", {"left_wheel_radius_m": 0.24, "right_wheel_radius_m": 0.242, "track_width_m": 0.55}
        ),
        odometry_equivalent=OdometryParams("twist_scale", {"linear_scale": 1.0, "angular_scale": 0.98}),
        nominal={"lidar": nominal},
        trajectory_tum="run1.truth.tum",
        scenario={"name": "figure_eight"},
        seed=5,
    )


def test_truth_layout_round_trip(tmp_path: Path) -> None:
    truth = _truth()
    path = tmp_path / "run1.truth.yaml"
    path.write_text(dumps_yaml(calibration_to_yaml_dict(truth)))
    back = load_calibration(path)
    assert back.odometry_in("twist_scale") == truth.odometry_equivalent
    assert back.odometry_in("diff_drive") == truth.odometry
    assert back.odometry_in("ackermann") is None
    assert back.trajectory_tum_path() == tmp_path / "run1.truth.tum"
    assert (back.scenario, back.seed) == ({"name": "figure_eight"}, 5)
    assert np.allclose(back.nominal["lidar"].T_base_sensor, truth.nominal["lidar"].T_base_sensor, atol=1e-12)
    assert _close(calibration_to_yaml_dict(back), calibration_to_yaml_dict(truth))
    assert not _close(calibration_to_yaml_dict(back), calibration_to_yaml_dict(Calibration("base_link", {})))


def _close(a: object, b: object) -> bool:
    """Nested equality, floats to 1e-12 (the YAML views are rounded from the 4x4 matrix)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(map(_close, a, b))
    if isinstance(a, float) or isinstance(b, float):
        return abs(a - b) <= 1e-12
    return a == b


def test_rpy_only_hand_written_file() -> None:
    cal = calibration_from_dict(
        {
            "sensors": {
                "cam": {"frame_id": "cam_link", "translation_m": [0, 0, 1], "rotation_rpy_rad": [0, 0, 1.5]}
            }
        }
    )
    assert cal.base_frame == "base_link" and cal.sensors["cam"].parent_frame == "base_link"
    assert np.allclose(cal.sensors["cam"].T_base_sensor, T_from_xyz_rpy([0, 0, 1], [0, 0, 1.5]))


def _sensor(**overrides: object) -> dict:
    entry = {
        "frame_id": "velodyne",
        "translation_m": [0.1, 0.0, 0.5],
        "rotation_rpy_rad": [0.0, 0.0, 0.0],
        "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0],
    }
    entry.update(overrides)
    return {k: v for k, v in entry.items() if v is not None}


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            {"sensors": {"lidar": _sensor(translation_m=None)}},
            r"'sensors\.lidar\.translation_m' must be present",
        ),
        ({"sensors": {"lidar": _sensor(translation_m=[1, 2])}}, r"translation_m' must be 3 finite numbers"),
        (
            {"sensors": {"lidar": _sensor(rotation_rpy_rad=[0, 0, 0.5])}},
            r"must be the rotation of quaternion_xyzw",
        ),
        (
            {"sensors": {"lidar": _sensor(quaternion_xyzw=[0, 0, 0, 0], rotation_rpy_rad=None)}},
            r"unit quaternion",
        ),
        (
            {"sensors": {"lidar": _sensor(rotation_rpy_rad=None, quaternion_xyzw=None)}},
            r"rotation_rpy_rad' must be",
        ),
        ({"sensors": {"lidar": "velodyne"}}, r"'sensors\.lidar' must be a mapping"),
        ({"base_frame": "base_link"}, r"'sensors' must be present"),
        ({"schema_version": 3, "sensors": {}}, r"'schema_version' must be 1"),
        ({"sensors": {}, "odometry": {"model": "twist_scale"}}, r"'odometry\.params' must be present"),
        ({"sensors": {}, "seed": "x"}, r"'seed' must be an integer"),
        (["not", "a", "mapping"], r"'<top level>' must be a mapping"),
    ],
)
def test_malformed_calibration(tmp_path: Path, data: object, match: str) -> None:
    path = tmp_path / "bad.truth.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(CalibtoolError, match=match) as info:
        load_calibration(path)
    assert "\n" not in str(info.value) and "docs/formats.md" in str(info.value)


def test_not_yaml_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("sensors: [unclosed\n")
    with pytest.raises(CalibtoolError, match="is not valid YAML"):
        load_calibration(path)
    with pytest.raises(CalibtoolError, match="not found"):
        load_calibration(tmp_path / "nope.yaml")
