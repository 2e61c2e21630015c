"""Config models: defaults, the Jeeves config, and rejection of wrong keys and values."""

from pathlib import Path

import pytest
import yaml

from calibtool.config import CalibConfig, config_from_dict, describe_config, dump_config, load_config
from calibtool.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_jeeves_config_describes_the_three_sensors():
    cfg = load_config(ROOT / "configs" / "jeeves.yaml")
    assert [s.name for s in cfg.sensors] == ["re05", "kinect", "xtion"]
    assert [s.type for s in cfg.sensors] == ["lidar", "rgbd", "rgbd"]
    assert cfg.robot.base_frame == "base_link"
    assert cfg.robot.odometry.model == "twist_scale"


def test_defaults_round_trip_through_yaml(tmp_path):
    cfg = load_config(ROOT / "configs" / "jeeves.yaml")
    path = tmp_path / "effective.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg


def test_describe_config_is_loadable_yaml():
    data = yaml.safe_load(describe_config())
    assert config_from_dict(data) == CalibConfig()


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"robot": {"base_frme": "base_link"}}, r"unknown key 'robot\.base_frme'"),
        (
            {"sensors": [{"name": "a", "topic": "/p", "type": "lidar", "max_rnage": 3}]},
            r"unknown key 'sensors\.0\.max_rnage'",
        ),
        ({"sensors": [{"name": "a", "topic": "/p", "type": "sonar"}]}, r"sensors\.0\.type"),
        ({"robot": {"odometry": {"model": "ackermann"}}}, r"robot\.odometry\.model"),
        ({"robot": {"odometry": {"prior_sigma_scale": -1}}}, r"prior_sigma_scale"),
        (
            {
                "sensors": [
                    {"name": "a", "topic": "/p", "type": "lidar"},
                    {"name": "a", "topic": "/q", "type": "rgbd"},
                ]
            },
            r"repeated: a",
        ),
        (
            {
                "sensors": [
                    {"name": "a", "topic": "/p", "type": "lidar", "initial_guess": {"source": "given"}}
                ]
            },
            r"needs translation_m",
        ),
        ({"sensors": [{"name": "bad name", "topic": "/p", "type": "lidar"}]}, r"sensor name"),
        ({"frontend": {"planes": {"rgbd": {"min_band_m": 0.1}}}}, r"min_band_m \(0\.1\) must not exceed"),
    ],
)
def test_wrong_keys_and_values_are_named(data, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict(data)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("42\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(scalar)
