"""Front-end settings: defaults, strictness, per-type selection."""

from __future__ import annotations

import pydantic
import pytest

from calibtool.frontend.settings import FrontendConfig, KissSettings, sensor_type_key
from calibtool.model import SensorType


def test_defaults_differ_per_sensor_type() -> None:
    cfg = FrontendConfig()
    assert cfg.kiss.for_type("lidar").deskew and not cfg.kiss.for_type("rgbd").deskew
    assert cfg.kiss.for_type(SensorType.RGBD).max_range_m == 5.0
    assert cfg.planes.for_type(SensorType.LIDAR).distance_threshold_m == 0.03


def test_unknown_key_is_rejected_by_name() -> None:
    with pytest.raises(pydantic.ValidationError, match="max_rnage_m"):
        FrontendConfig.model_validate({"kiss": {"lidar": {"max_rnage_m": 3.0}}})


def test_settings_are_frozen_and_validated() -> None:
    cfg = FrontendConfig()
    with pytest.raises(pydantic.ValidationError):
        cfg.keyframes.min_translation_m = 1.0  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError, match="min_range_m"):
        KissSettings(min_range_m=5.0, max_range_m=4.0)
    with pytest.raises(pydantic.ValidationError):
        FrontendConfig.model_validate({"planes": {"lidar": {"voxel_size_m": -0.1}}})


def test_round_trip_through_plain_data() -> None:
    cfg = FrontendConfig.model_validate({"association": {"match_to": "fused"}})
    assert FrontendConfig.model_validate(cfg.model_dump()) == cfg


def test_sensor_type_key() -> None:
    assert sensor_type_key(SensorType.LIDAR) == "lidar"
    assert sensor_type_key("RGBD") == "rgbd"
    with pytest.raises(ValueError, match="radar"):
        sensor_type_key("radar")


def test_laser2d_has_its_own_strict_sections() -> None:
    cfg = FrontendConfig()
    assert sensor_type_key(SensorType.LASER2D) == "laser2d"
    assert cfg.kiss.for_type("laser2d") is cfg.kiss.laser2d and cfg.kiss.laser2d.deskew
    assert cfg.kiss.laser2d.voxel_size_m < cfg.kiss.lidar.voxel_size_m
    assert cfg.planes.laser2d.tilt_sigma_rad > 0
    with pytest.raises(ValueError, match=r"planes\.laser2d"):
        cfg.planes.for_type("laser2d")
    with pytest.raises(pydantic.ValidationError, match="max_line"):
        FrontendConfig.model_validate({"planes": {"laser2d": {"max_line": 3}}})
    with pytest.raises(pydantic.ValidationError, match="voxel_size_m"):
        FrontendConfig.model_validate({"planes": {"laser2d": {"voxel_size_m": 0.05}}})  # lines have no voxel
