"""The primitive library, rollouts (the simulator's poses exactly) and schedules of the same motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibtool.errors import SimulationError
from calibtool.planning.candidates import (
    Primitive,
    extend,
    limits_spec,
    motion_spec,
    primitive_library,
    rollout,
    schedule_rows,
)
from calibtool.planning.settings import PlanningLimits
from calibtool.sim.motion import plan_trajectory
from calibtool.sim.specs import MotionSpec

LIMITS = PlanningLimits()
START_XY = (1.5, -0.7)
START_YAW = 2.1


def _by_label(limits: PlanningLimits = LIMITS) -> dict[str, Primitive]:
    return {p.label: p for p in primitive_library(limits)}


def test_library_labels_items_and_compounds():
    lib = _by_label()
    assert len(lib) == len(primitive_library(LIMITS))  # labels are unique
    for label in (
        "straight +1.0 m",
        "straight -0.5 m",
        "straight +2.0 m",
        "spin -180°",
        "spin +360°",
        "arc r=1.0 m left 90°",
        "arc r=0.5 m right 90°",
        "back-and-forth 1.0 m",
        "square 1.0 m left",
    ):
        assert label in lib, label
    assert lib["straight -0.5 m"].items == ({"straight": {"distance_m": -0.5}},)
    assert lib["arc r=2.0 m right 90°"].items == ({"arc": {"radius_m": 2.0, "angle_rad": -math.pi / 2}},)
    assert len(lib["square 1.0 m right"].items) == 8
    # the figure-eight radius follows v_max / w_max within 0.6-0.9 m
    eights = [p for p in lib.values() if p.label.startswith("figure-eight")]
    assert [p.items[0]["figure_eight"]["radius_m"] for p in eights] == [0.6]  # 0.5 / 0.8 = 0.625
    slow_turn = _by_label(PlanningLimits(v_max_mps=0.6, w_max_radps=0.8))
    assert "figure-eight r=0.75 m" in slow_turn
    # every entry is a valid motion, and copies do not share state with the library
    for p in lib.values():
        motion_spec(p.motion_items(), LIMITS)
    items = lib["spin +90°"].motion_items()
    items[0]["spin"]["angle_rad"] = 0.1
    assert lib["spin +90°"].items[0]["spin"]["angle_rad"] == pytest.approx(math.pi / 2)


def test_primitives_reach_their_nominal_distances_and_angles():
    lib = _by_label()
    r = rollout((0.0, 0.0), 0.0, lib["straight -2.0 m"].motion_items(), LIMITS)
    assert r.xy_m[-1] == pytest.approx([-2.0, 0.0], abs=1e-9) and r.distance_m == pytest.approx(2.0)
    r = rollout((0.0, 0.0), 0.0, lib["arc r=1.0 m left 90°"].motion_items(), LIMITS)
    assert r.xy_m[-1] == pytest.approx([1.0, 1.0], abs=1e-6) and r.yaw_rad[-1] == pytest.approx(math.pi / 2)
    r = rollout((0.0, 0.0), 0.0, lib["square 1.0 m right"].motion_items(), LIMITS)
    assert r.xy_m[-1] == pytest.approx([0.0, 0.0], abs=1e-6) and r.yaw_rad[-1] == pytest.approx(-2 * math.pi)
    assert len(r.primitive_end_s) == 8 and r.primitive_end_s[-1] == pytest.approx(r.duration_s)
    assert np.all(np.diff(r.primitive_end_s) > 0)
    assert r.v_mps[0] == 0.0 and r.v_mps[-1] == 0.0
    assert np.max(np.abs(r.v_mps)) <= LIMITS.v_max_mps + 1e-12
    assert np.max(np.abs(r.w_radps)) <= LIMITS.w_max_radps + 1e-12


def _sequence() -> list[dict]:
    lib = _by_label()
    return [
        *lib["spin -90°"].motion_items(),
        *lib["figure-eight r=0.60 m"].motion_items(),
        *lib["back-and-forth 0.5 m"].motion_items(),
        *lib["arc r=0.5 m right 90°"].motion_items(),
        *lib["straight +1.0 m"].motion_items(),
    ]


def test_rollout_reproduces_the_simulator_trajectory_from_the_start_pose():
    items = _sequence()
    r = rollout(START_XY, START_YAW, items, LIMITS, dt_s=0.02)
    traj = plan_trajectory(motion_spec(items, LIMITS), duration_s=r.duration_s)
    assert traj.duration_ns * 1e-9 == pytest.approx(r.duration_s)
    xyy = traj.sample(r.t_s * 1e9)
    c, s = math.cos(START_YAW), math.sin(START_YAW)
    x = START_XY[0] + c * xyy[:, 0] - s * xyy[:, 1]
    y = START_XY[1] + s * xyy[:, 0] + c * xyy[:, 1]
    np.testing.assert_allclose(r.xy_m, np.column_stack([x, y]), atol=1e-12)
    np.testing.assert_allclose(r.yaw_rad, START_YAW + xyy[:, 2], atol=1e-12)
    assert r.t_s[0] == 0.0 and r.t_s[-1] == pytest.approx(r.duration_s)
    assert np.all(np.diff(r.t_s) > 0)
    assert len(r.primitive_end_s) == len(items)
    # speeds agree with the pose increments
    v_from_xy = np.hypot(*np.diff(r.xy_m, axis=0).T) / np.diff(r.t_s)
    v_mid = np.abs(0.5 * (r.v_mps[1:] + r.v_mps[:-1]))
    assert np.max(np.abs(v_from_xy - v_mid)) <= LIMITS.a_max_mps2 * 0.02 / 4 + 1e-6  # a corner inside a step


def test_extending_a_rollout_equals_driving_the_joined_items():
    items = _sequence()
    head = rollout(START_XY, START_YAW, items[:2], LIMITS)
    grown = extend(extend(head, items[2:4]), items[4:])
    whole = rollout(START_XY, START_YAW, items, LIMITS)
    assert grown.duration_s == pytest.approx(whole.duration_s, abs=1e-9)
    assert grown.distance_m == pytest.approx(whole.distance_m, abs=1e-9)
    assert grown.primitive_end_s == pytest.approx(whole.primitive_end_s, abs=1e-9)
    assert np.all(np.diff(grown.t_s) > 0)
    traj = plan_trajectory(motion_spec(items, LIMITS), duration_s=whole.duration_s)
    xyy = traj.sample(grown.t_s * 1e9)
    c, s = math.cos(START_YAW), math.sin(START_YAW)
    expected = np.column_stack(
        [START_XY[0] + c * xyy[:, 0] - s * xyy[:, 1], START_XY[1] + s * xyy[:, 0] + c * xyy[:, 1]]
    )
    np.testing.assert_allclose(grown.xy_m, expected, atol=1e-9)
    np.testing.assert_allclose(grown.yaw_rad, START_YAW + xyy[:, 2], atol=1e-9)
    np.testing.assert_allclose(
        grown.v_mps, np.interp(grown.t_s, whole.t_s, whole.v_mps), atol=LIMITS.a_max_mps2 * 0.01
    )


def test_schedule_drives_the_same_motion_within_millimetres():
    items = _sequence()
    r = rollout(START_XY, START_YAW, items, LIMITS)
    rows = schedule_rows(r)
    assert rows[0] == [0.0, 0.0, 0.0] and rows[-1][0] == pytest.approx(r.duration_s)
    assert len(rows) < len(r.t_s) / 10  # a few rows per primitive, not every sample
    sched = MotionSpec.model_validate({"limits": limits_spec(LIMITS).model_dump(), "schedule": rows})
    t_end = r.duration_s
    a = plan_trajectory(sched, duration_s=t_end)
    b = plan_trajectory(motion_spec(items, LIMITS), duration_s=t_end)
    times = np.linspace(0, t_end * 1e9, 200)
    d = a.sample(times) - b.sample(times)
    assert np.max(np.hypot(d[:, 0], d[:, 1])) < 0.02
    assert np.max(np.abs(d[:, 2])) < math.radians(0.5)
    # a cap on the rows that cannot keep the tolerance is refused, not met by a cruder schedule
    assert schedule_rows(r, max_rows=len(rows)) == rows
    with pytest.raises(ValueError, match="more than max_rows"):
        schedule_rows(r, max_rows=len(rows) - 1)
    coarse = schedule_rows(r, max_rows=12, tolerance=1.0)
    assert len(coarse) <= 12
    MotionSpec.model_validate({"limits": limits_spec(LIMITS).model_dump(), "schedule": coarse})


def test_bad_items_and_arguments():
    with pytest.raises(SimulationError, match="unknown primitive 'hop'"):
        rollout((0, 0), 0.0, [{"hop": {"height_m": 1.0}}], LIMITS)
    with pytest.raises(SimulationError, match="distance_m"):
        rollout((0, 0), 0.0, [{"straight": {"distance_m": 0.0}}], LIMITS)
    with pytest.raises(ValueError, match="dt_s"):
        rollout((0, 0), 0.0, [{"spin": {"angle_rad": 1.0}}], LIMITS, dt_s=0.0)
    with pytest.raises(ValueError, match="at least one item"):
        rollout((0, 0), 0.0, [], LIMITS)
    r = rollout((0, 0), 0.0, [{"spin": {"angle_rad": 1.0}}], LIMITS)
    with pytest.raises(ValueError, match="max_rows"):
        schedule_rows(r, max_rows=1)
