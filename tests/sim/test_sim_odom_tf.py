"""Odometry on /tf only (``drive.publish_odometry: false``, ``odom_tf_only``, ``--odom-tf-only``):
no nav_msgs/Odometry topic, and the /tf transforms are the odometry that would have been written."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calibtool.errors import SimulationError
from calibtool.pipeline.simulate import simulate
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world
from calibtool.sim.truth import load_tum


def _odom_poses(messages: list[tuple[int, Any]]) -> list[tuple[int, str, str, tuple[float, ...]]]:
    out = []
    for log_ns, m in messages:
        p, q = m.pose.pose.position, m.pose.pose.orientation
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        assert log_ns == stamp
        out.append((stamp, m.header.frame_id, m.child_frame_id, (p.x, p.y, p.z, q.x, q.y, q.z, q.w)))
    return out


def _tf_poses(messages: list[tuple[int, Any]]) -> list[tuple[int, str, str, tuple[float, ...]]]:
    out = []
    for log_ns, m in messages:
        (tr,) = m.transforms
        t, q = tr.transform.translation, tr.transform.rotation
        stamp = tr.header.stamp.sec * 1_000_000_000 + tr.header.stamp.nanosec
        assert log_ns == stamp
        out.append((stamp, tr.header.frame_id, tr.child_frame_id, (t.x, t.y, t.z, q.x, q.y, q.z, q.w)))
    return out


@pytest.mark.parametrize(
    ("frames", "child"),
    [
        ({}, "base_link"),
        ({"base_link_height_m": 0.12, "footprint_frame": "base_footprint"}, "base_footprint"),
    ],
)
def test_tf_only_carries_the_odometry_that_would_have_been_written(
    tmp_path: Path,
    frames: dict[str, Any],
    child: str,
    small_room: dict[str, Any],
    short_motion: dict[str, Any],
    messages_of: Any,
) -> None:
    kw: dict[str, Any] = {"seed": 4, "robot_overrides": frames or None, "duration_s": 2.0}
    full = simulate(small_room, "laser2d_base", short_motion, tmp_path / "full", **kw)
    tf_only = simulate(
        small_room, "laser2d_base", short_motion, tmp_path / "tf_only", odom_tf_only=True, **kw
    )
    assert "/odom" in full.message_counts and "/odom" not in tf_only.message_counts
    assert set(tf_only.message_counts) == set(full.message_counts) - {"/odom"}
    odom = _odom_poses(messages_of(full.log_path, "/odom"))
    tf = _tf_poses(messages_of(tf_only.log_path, "/tf"))
    assert tf == odom  # same stamps, frames, poses: the same wheel odometry (errors included)
    assert {(p, c) for _, p, c, _ in tf} == {("odom", child)}
    step = np.diff([s for s, *_ in tf])
    assert np.all(step == round(1e9 / load_robot("laser2d_base").drive.rate_hz))  # the odometry rate
    # the wheel errors are in it: the final heading is off the true one (biased track width)
    stamps, poses = load_tum(tf_only.trajectory_path)
    k = int(np.searchsorted(stamps, tf[-1][0]))
    assert stamps[k] == tf[-1][0]
    qz, qw = tf[-1][3][5:]
    yaw_err = 2 * np.arctan2(qz, qw) - np.arctan2(poses[k, 1, 0], poses[k, 0, 0])
    assert abs(yaw_err) > 3e-3
    scans = [m.ranges for _, m in messages_of(full.log_path, "/scan")]
    scans_tf = [m.ranges for _, m in messages_of(tf_only.log_path, "/scan")]
    assert all(np.array_equal(a, b) for a, b in zip(scans, scans_tf, strict=True))
    effective = yaml.safe_load(tf_only.truth_path.read_text())["scenario"]["effective"]["robot"]["drive"]
    assert effective["publish_odometry"] is False and effective["publish_tf"] is True
    assert (
        "publish_odometry"
        not in yaml.safe_load(full.truth_path.read_text())["scenario"]["effective"]["robot"]["drive"]
    )


def test_lost_tf_messages_do_not_depend_on_the_odometry_topic(
    small_room: dict[str, Any], short_motion: dict[str, Any]
) -> None:
    def faults(publish_odometry: bool) -> Any:
        drive = {"drop_fraction": 0.2, "publish_odometry": publish_odometry}
        robot = load_robot("laser2d_base", {"drive": drive})
        return prepare(load_world(small_room), robot, load_motion(short_motion), seed=2).faults

    with_topic, tf_only = faults(True), faults(False)
    assert "/odom" in with_topic.dropped and "/odom" not in tf_only.dropped
    assert np.array_equal(tf_only.dropped["/tf"].lost, with_topic.dropped["/tf"].lost)
    assert tf_only.dropped["/tf"].lost.any()


def test_a_drive_without_any_odometry_is_refused() -> None:
    with pytest.raises(
        SimulationError, match=r"publish_odometry and publish_tf are both false.*set one of them"
    ):
        load_robot("jeeves", {"drive": {"publish_odometry": False, "publish_tf": False}})


def test_cli_odom_tf_only(tmp_path: Path, small_room: dict[str, Any], short_motion: dict[str, Any]) -> None:
    import json

    from typer.testing import CliRunner

    from calibtool.cli import app

    (tmp_path / "room.yaml").write_text(yaml.safe_dump(small_room))
    (tmp_path / "short.yaml").write_text(yaml.safe_dump(short_motion))
    args = ["simulate", "--world", str(tmp_path / "room.yaml"), "--motion", str(tmp_path / "short.yaml")]
    args += ["--robot", "laser2d_base", "--duration", "1.0", "--odom-tf-only", "--json"]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "log")])
    assert res.exit_code == 0, res.output
    messages = json.loads(res.output)["messages"]
    assert "/odom" not in messages and messages["/tf"] > 0 and messages["/scan"] > 0
