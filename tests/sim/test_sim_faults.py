"""Injected faults: wheel-slip bursts, lost messages, a LiDAR without point times; all off by default."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibtool.errors import SimulationError
from calibtool.pipeline.simulate import simulate, simulate_scenario
from calibtool.sim.engine import stream_rng
from calibtool.sim.loading import load_motion, load_robot, load_scenario
from calibtool.sim.motion import plan_trajectory
from calibtool.sim.odometry import generate_slip_bursts, simulate_odometry, slip_factors
from calibtool.sim.specs import SlipBurstSpec, SlipSpec
from calibtool.sim.truth import load_truth

S = 1_000_000_000
TICK_RAD = 2 * np.pi / 4096


def _digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _sim(out: Path, room: dict[str, Any], sensors: dict[str, Any], motion: dict[str, Any], **kw: Any) -> Any:
    """Simulate into ``out/log`` (one log name for all, so equal runs give equal bytes)."""
    out.mkdir(parents=True)
    return simulate(room, "jeeves", motion, out / "log", fmt="mcap", seed=5, robot_overrides=sensors, **kw)


def _joint_angles(messages_of: Any, log: Path) -> tuple[np.ndarray, np.ndarray]:
    msgs = messages_of(log, "/joint_states")
    stamps = np.array([m.header.stamp.sec * S + m.header.stamp.nanosec for _, m in msgs])
    return stamps, np.array([np.asarray(m.position) for _, m in msgs])


def test_slip_factors_scale_the_overlapping_share() -> None:
    stamps = np.array([0, 1, 2, 3, 4]) * (S // 10)  # 0.1 s steps
    f = slip_factors(stamps, [SlipBurstSpec(start_s=0.15, duration_s=0.1, left_frac=0.4, right_frac=-0.2)])
    assert np.allclose(f[:, 0], [1.0, 1.2, 1.2, 1.0])  # half of [0.1, 0.2] and half of [0.2, 0.3]
    assert np.allclose(f[:, 1], [1.0, 0.9, 0.9, 1.0])


def test_slip_changes_the_encoders_only_inside_the_burst(limits: dict[str, float]) -> None:
    drive = load_robot("jeeves").drive
    traj = plan_trajectory(load_motion({"limits": limits, "primitives": [{"straight": {"distance_m": 2.0}}]}))
    burst = SlipBurstSpec(start_s=2.0, duration_s=1.0, left_frac=0.3, right_frac=0.0)
    clean = simulate_odometry(traj, drive, stream_rng(2, "drive"))
    slip = simulate_odometry(traj, drive, stream_rng(2, "drive"), slip_bursts=[burst])
    t_s = clean.stamps_ns * 1e-9
    before = t_s <= 2.0
    assert np.array_equal(slip.wheel_angle_rad[before], clean.wheel_angle_rad[before])
    assert np.array_equal(slip.x_m[before], clean.x_m[before])
    i0, i1 = np.searchsorted(t_s, [2.0, 3.0])
    gained_clean = clean.wheel_angle_rad[i1] - clean.wheel_angle_rad[i0]
    gained_slip = slip.wheel_angle_rad[i1] - slip.wheel_angle_rad[i0]
    assert gained_slip[0] == pytest.approx(1.3 * gained_clean[0], abs=2 * TICK_RAD)
    assert gained_slip[1] == pytest.approx(gained_clean[1], abs=2 * TICK_RAD)
    assert gained_clean[0] > 1.0  # the wheel turns in the burst: the test can see the factor
    after = np.diff(slip.wheel_angle_rad[i1:], axis=0) - np.diff(clean.wheel_angle_rad[i1:], axis=0)
    assert np.abs(after).max() <= TICK_RAD * 1.001  # the same increments again (quantization aside)
    # the odometry saw the left wheel run ahead: a turn to the right that the robot never made
    assert slip.yaw_rad[-1] < clean.yaw_rad[-1] - 0.1


def test_generated_slip_bursts() -> None:
    spec = SlipSpec(count=4, duration_s=0.5, max_frac=0.3)
    bursts = generate_slip_bursts(spec, 20 * S, np.random.default_rng(1))
    starts = np.array([b.start_s for b in bursts])
    assert len(bursts) == 4 and np.all(np.diff(starts) >= 0.5) and starts[-1] + 0.5 <= 20.0
    assert all(0 <= b.left_frac <= 0.3 and 0 <= b.right_frac <= 0.3 for b in bursts)
    assert [b.model_dump() for b in generate_slip_bursts(spec, 20 * S, np.random.default_rng(1))] == [
        b.model_dump() for b in bursts
    ]
    with pytest.raises(SimulationError, match="do not fit"):
        generate_slip_bursts(
            SlipSpec(count=10, duration_s=3.0, max_frac=0.1), 20 * S, np.random.default_rng(1)
        )


def test_slip_in_the_log_and_truth(
    tmp_path: Path,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    messages_of: Any,
) -> None:
    burst = {"start_s": 2.0, "duration_s": 0.6, "left_frac": 0.0, "right_frac": 0.5}
    faulty = {
        **light_sensors,
        "drive": {"slip_bursts": [burst], "slip": {"count": 2, "duration_s": 0.2, "max_frac": 0.2}},
    }
    clean = _sim(tmp_path / "clean", small_room, light_sensors, short_motion)
    slip = _sim(tmp_path / "slip", small_room, faulty, short_motion)
    faults = load_truth(slip.truth_path)["scenario"]["faults"]
    recorded = faults["slip_bursts"]
    assert len(recorded) == 3 and burst in recorded
    assert [b["start_s"] for b in recorded] == sorted(b["start_s"] for b in recorded)
    # ground truth unchanged: same trajectory, same extrinsics and wheel geometry
    assert slip.trajectory_path.read_bytes() == clean.trajectory_path.read_bytes()
    t_clean, t_slip = load_truth(clean.truth_path), load_truth(slip.truth_path)
    assert t_slip["sensors"] == t_clean["sensors"] and t_slip["odometry"] == t_clean["odometry"]
    # joint states, /odom and /tf carry the slipping encoders
    st, q_clean = _joint_angles(messages_of, clean.log_path)
    _, q_slip = _joint_angles(messages_of, slip.log_path)
    t_s = (st - st[0]) * 1e-9
    first = min(b["start_s"] for b in recorded)
    assert np.array_equal(q_slip[t_s <= first], q_clean[t_s <= first])
    i0, i1 = np.searchsorted(t_s, [2.0, 2.6])
    gained = q_slip[i1] - q_slip[i0], q_clean[i1] - q_clean[i0]
    assert gained[0][1] == pytest.approx(1.5 * gained[1][1], abs=2 * TICK_RAD)
    assert abs(gained[1][1]) > 0.5
    odom_clean = messages_of(clean.log_path, "/odom")
    odom_slip = messages_of(slip.log_path, "/odom")
    tf_slip = messages_of(slip.log_path, "/tf")
    assert odom_slip[-1][1].pose.pose.position.y != pytest.approx(
        odom_clean[-1][1].pose.pose.position.y, abs=1e-3
    )
    last_tf = tf_slip[-1][1].transforms[0].transform.translation
    assert last_tf.y == odom_slip[-1][1].pose.pose.position.y


def test_lost_messages_are_missing_from_the_log(
    tmp_path: Path,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    clouds_of: Any,
) -> None:
    from calibtool.io import open_log

    sensors = {
        "drive": {"drop_fraction": 0.05},
        "sensors": {name: {**cfg, "drop_fraction": 0.2} for name, cfg in light_sensors["sensors"].items()},
    }
    clean = _sim(tmp_path / "clean", small_room, light_sensors, short_motion)
    lossy = _sim(tmp_path / "lossy", small_room, sensors, short_motion)
    dropped = load_truth(lossy.truth_path)["scenario"]["faults"]["dropped_messages"]
    assert set(dropped) == {
        "/odom",
        "/tf",
        "/joint_states",
        "/re05/points",
        "/kinect/depth/points",
        "/xtion/depth/points",
    }
    with open_log(clean.log_path) as log:
        counts_clean = {t: i.count for t, i in log.topics.items()}
    with open_log(lossy.log_path) as log:
        counts = {t: i.count for t, i in log.topics.items()}
    for topic, d in dropped.items():
        assert d["total"] == counts_clean[topic]
        assert counts[topic] == d["total"] - d["count"], topic
    assert sum(d["count"] for d in dropped.values()) > 5
    assert (
        len({tuple(d["stamps_ns"]) for t, d in dropped.items() if t in ("/odom", "/tf", "/joint_states")}) > 1
    )
    # the clouds that are written are those of the loss-free run, minus the lost stamps
    kept = {(c.topic, c.stamp_ns): c for c in clouds_of(lossy.log_path)}
    ref = clouds_of(clean.log_path)
    lost = {(t, s) for t, d in dropped.items() for s in d["stamps_ns"]}
    for c in ref:
        key = (c.topic, c.stamp_ns)
        if c.topic.endswith("points"):
            assert (key in lost) != (key in kept)
            if key in kept:
                assert np.array_equal(kept[key].xyz, c.xyz, equal_nan=True)
    assert counts["/tf_static"] == 1


def test_lidar_without_point_time_field(
    tmp_path: Path,
    small_room: dict[str, Any],
    light_sensors: dict[str, Any],
    short_motion: dict[str, Any],
    clouds_of: Any,
) -> None:
    no_t = {
        "sensors": {
            **light_sensors["sensors"],
            "re05": {**light_sensors["sensors"]["re05"], "point_time_field": False},
        }
    }
    with_t = _sim(tmp_path / "t", small_room, light_sensors, short_motion)
    without = _sim(tmp_path / "no_t", small_room, no_t, short_motion)
    a = [c for c in clouds_of(with_t.log_path) if c.topic == "/re05/points"]
    b = [c for c in clouds_of(without.log_path) if c.topic == "/re05/points"]
    assert a[0].field_names == ("x", "y", "z", "intensity", "t")
    assert all(c.field_names == ("x", "y", "z", "intensity") for c in b)
    # still cast with motion distortion: the same points as the cloud with times
    assert len(a) == len(b) and all(np.array_equal(p.xyz, q.xyz) for p, q in zip(a, b, strict=True))
    assert (
        load_truth(without.truth_path)["scenario"]["effective"]["robot"]["sensors"]["re05"][
            "point_time_field"
        ]
        is False
    )


def test_faults_are_off_by_default_and_deterministic(
    tmp_path: Path, small_room: dict[str, Any], light_sensors: dict[str, Any], short_motion: dict[str, Any]
) -> None:
    explicit_defaults = {
        "drive": {"drop_fraction": 0.0, "slip_bursts": [], "slip": None},
        "sensors": {n: {**c, "drop_fraction": 0.0} for n, c in light_sensors["sensors"].items()},
    }
    explicit_defaults["sensors"]["re05"]["point_time_field"] = True
    plain = _sim(tmp_path / "plain", small_room, light_sensors, short_motion)
    same = _sim(tmp_path / "same", {**small_room, "people": []}, explicit_defaults, short_motion)
    assert _digest(plain.log_path) == _digest(same.log_path)
    assert plain.truth_path.read_bytes() == same.truth_path.read_bytes()
    assert "faults" not in load_truth(plain.truth_path)["scenario"]
    # every fault at once, twice: the same bytes
    faulty = {
        "drive": {"drop_fraction": 0.05, "slip": {"count": 2, "duration_s": 0.3, "max_frac": 0.3}},
        "sensors": {n: {**c, "drop_fraction": 0.1} for n, c in light_sensors["sensors"].items()},
    }
    crowd = {"count": 2, "area": {"min_xy_m": [-2.5, -2.0], "max_xy_m": [2.5, 2.0]}}
    runs = [_sim(tmp_path / f"f{i}", {**small_room, "crowd": crowd}, faulty, short_motion) for i in range(2)]
    assert _digest(runs[0].log_path) == _digest(runs[1].log_path)
    assert runs[0].truth_path.read_bytes() == runs[1].truth_path.read_bytes()
    assert _digest(runs[0].log_path) != _digest(plain.log_path)


def test_crowd_scenario_file_and_world_overrides(tmp_path: Path) -> None:
    spec, _ = load_scenario("jeeves_room_fig8_crowd")
    assert len(spec.world_overrides["people"]) == 3
    assert len(spec.robot_overrides["drive"]["slip_bursts"]) == 3
    small = {
        "name": "crowd_short",
        "world": "room",
        "robot": "jeeves",
        "motion": "spin_in_place",
        "duration_s": 2.0,
        "world_overrides": spec.world_overrides,
        "robot_overrides": {
            "sensors": {"re05": {"rate_hz": 2.0, "azimuth_steps": 90}, "kinect": None, "xtion": None}
        },
    }
    s = simulate_scenario(small, tmp_path / "log")
    people = load_truth(s.truth_path)["scenario"]["faults"]["people"]
    assert [p["name"] for p in people] == ["walker_west", "walker_east", "walker_south"]
    assert all(p["time_on_footprint_s"] == 0.0 for p in people)
