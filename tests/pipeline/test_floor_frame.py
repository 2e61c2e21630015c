"""Where the floor is in base_link: from the TF tree, the config, or stated as an assumption."""

import numpy as np
import pytest

from calibtool.config import config_from_dict
from calibtool.errors import LogError
from calibtool.io import TfBuffer
from calibtool.model import TransformStamped
from calibtool.pipeline.floor_frame import resolve_floor

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _tf(parent: str, child: str, xyz, static: bool = True, stamp: int = 0, quat=IDENTITY) -> TransformStamped:
    return TransformStamped(stamp, parent, child, np.asarray(xyz, float), np.asarray(quat, float), static)


def _buffer(*transforms: TransformStamped) -> TfBuffer:
    tf = TfBuffer()
    tf.add_all(transforms)
    return tf


def test_base_footprint_in_tf_static_gives_the_floor_below_base_link() -> None:
    tf = _buffer(
        _tf("base_footprint", "base_link", [0.0, 0.0, 0.12]), _tf("base_link", "laser", [0.1, 0, 0.3])
    )
    floor = resolve_floor(config_from_dict({}), tf, "base_link", "base_link")
    assert floor.source == "tf" and floor.z_base_m == pytest.approx(-0.12)
    assert "0.120 m above" in floor.statement and floor.T_odomchild_base is None


def test_odometry_of_base_footprint_is_carried_to_base_link() -> None:
    tf = _buffer(
        _tf("base_footprint", "base_link", [0.02, 0.0, 0.3]),
        *[_tf("odom", "base_footprint", [0.1 * k, 0, 0], static=False, stamp=k * 10**8) for k in range(5)],
    )
    floor = resolve_floor(config_from_dict({}), tf, "base_link", "base_footprint")
    assert floor.source == "tf" and floor.z_base_m == pytest.approx(-0.3)
    assert floor.T_odomchild_base is not None
    np.testing.assert_allclose(floor.T_odomchild_base[:3, 3], [0.02, 0.0, 0.3])


def test_a_constant_transform_on_tf_counts_as_the_mounting() -> None:
    tf = _buffer(
        *[_tf("base_footprint", "base_link", [0, 0, 0.2], static=False, stamp=k * 10**8) for k in range(5)]
    )
    floor = resolve_floor(config_from_dict({}), tf, "base_link", "base_link")
    assert floor.source == "tf" and floor.z_base_m == pytest.approx(-0.2)


def test_a_moving_footprint_transform_is_refused_in_one_line() -> None:
    tf = _buffer(
        *[
            _tf("base_footprint", "base_link", [0, 0, 0.2 + 0.01 * k], static=False, stamp=k * 10**8)
            for k in range(5)
        ]
    )
    with pytest.raises(LogError, match="moves during the log") as info:
        resolve_floor(config_from_dict({}), tf, "base_link", "base_link")
    assert "\n" not in str(info.value)


def test_the_config_overrides_the_tree() -> None:
    tf = _buffer(_tf("base_footprint", "base_link", [0.0, 0.0, 0.12]))
    floor = resolve_floor(config_from_dict({"frontend": {"floor": {"z_base_m": -0.1}}}), tf, "base_link", "")
    assert floor.source == "config" and floor.z_base_m == pytest.approx(-0.1)


def test_without_a_footprint_the_assumption_is_stated() -> None:
    tf = _buffer(_tf("base_link", "laser", [0.1, 0, 0.3]))
    floor = resolve_floor(config_from_dict({}), tf, "base_link", "base_link")
    assert floor.source == "assumed" and floor.z_base_m == 0.0
    assert "assuming base_link lies on it" in floor.statement and "frontend.floor.z_base_m" in floor.statement


def test_a_tilted_footprint_is_not_taken_as_the_floor() -> None:
    tilt = np.array([np.sin(0.1), 0.0, 0.0, np.cos(0.1)])  # 11.5 degrees about x
    tf = _buffer(_tf("base_footprint", "base_link", [0.0, 0.0, 0.12], quat=tilt))
    assert resolve_floor(config_from_dict({}), tf, "base_link", "base_link").source == "assumed"
