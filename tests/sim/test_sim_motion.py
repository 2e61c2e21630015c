"""Motion programs: primitives reproduce their distances and angles and respect the limits."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from calibtool.sim.loading import load_motion
from calibtool.sim.motion import DT_NS, Trapezoid, motion_duration_s, plan_trajectory

DT = DT_NS * 1e-9


def _plan(limits: dict[str, float], *prims: dict[str, Any], duration_s: float | None = None) -> Any:
    return plan_trajectory(load_motion({"limits": limits, "primitives": list(prims)}), duration_s)


def _check_limits(tr: Any, lim: dict[str, float]) -> None:
    tol = 1e-6
    assert np.abs(tr.v_mps).max() <= lim["v_max_mps"] + tol
    assert np.abs(tr.w_radps).max() <= lim["w_max_radps"] + tol
    # per-step means: their differences bound the acceleration (one extra step of slack)
    assert np.abs(np.diff(tr.v_mps)).max() / DT <= lim["a_max_mps2"] * 1.02 + tol
    assert np.abs(np.diff(tr.w_radps)).max() / DT <= lim["alpha_max_radps2"] * 1.02 + tol


def test_trapezoid_profile() -> None:
    p = Trapezoid.plan(2.0, 0.5, 0.5)
    assert p.v_peak == pytest.approx(0.5)
    assert p.duration == pytest.approx(2 * 1.0 + (2.0 - 0.5) / 0.5)
    tri = Trapezoid.plan(0.1, 0.5, 0.5)
    assert tri.v_peak == pytest.approx(math.sqrt(0.05))
    assert tri.position(np.array([tri.duration]))[0] == pytest.approx(0.1)


@pytest.mark.parametrize("distance", [2.0, -0.7, 0.05])
def test_straight_distance_and_limits(limits: dict[str, float], distance: float) -> None:
    tr = _plan(limits, {"straight": {"distance_m": distance}})
    assert tr.x_m[-1] == pytest.approx(distance, abs=1e-9)
    assert np.abs(tr.y_m).max() < 1e-12
    assert np.abs(tr.yaw_rad).max() < 1e-12
    assert np.all(np.sign(tr.v_mps[tr.v_mps != 0]) == np.sign(distance))
    _check_limits(tr, limits)


def test_spin_angle_and_limits(limits: dict[str, float]) -> None:
    tr = _plan(limits, {"spin": {"angle_rad": -4.0, "w_radps": 0.6}})
    assert tr.yaw_rad[-1] == pytest.approx(-4.0, abs=1e-9)
    assert np.abs(tr.x_m).max() < 1e-12
    assert np.abs(tr.w_radps).max() <= 0.6 + 1e-9
    _check_limits(tr, limits)


def test_arc_ends_on_the_circle(limits: dict[str, float]) -> None:
    R, th = 1.2, 1.3
    tr = _plan(limits, {"arc": {"radius_m": R, "angle_rad": th}})
    assert tr.yaw_rad[-1] == pytest.approx(th, abs=1e-6)
    assert tr.x_m[-1] == pytest.approx(R * math.sin(th), abs=1e-5)
    assert tr.y_m[-1] == pytest.approx(R * (1 - math.cos(th)), abs=1e-5)
    # curvature w / v stays 1 / R while moving
    moving = np.abs(tr.v_mps) > 1e-3
    assert np.allclose(tr.w_radps[moving] / tr.v_mps[moving], 1 / R, rtol=1e-3)
    _check_limits(tr, limits)


def test_right_arc_turns_right(limits: dict[str, float]) -> None:
    tr = _plan(limits, {"arc": {"radius_m": 1.0, "angle_rad": -0.5}})
    assert tr.yaw_rad[-1] == pytest.approx(-0.5, abs=1e-6)
    assert tr.y_m[-1] < 0


def test_figure_eight_closes_and_turns_both_ways(limits: dict[str, float]) -> None:
    R = 0.9
    tr = _plan(limits, {"figure_eight": {"radius_m": R, "loops": 2}})
    assert math.hypot(tr.x_m[-1], tr.y_m[-1]) < 0.05
    assert abs(tr.yaw_rad[-1]) < 1e-6
    assert tr.w_radps.max() > 0.4 and tr.w_radps.min() < -0.4
    assert tr.y_m.max() == pytest.approx(2 * R, abs=0.05)
    assert tr.y_m.min() == pytest.approx(-2 * R, abs=0.05)
    assert np.all(tr.v_mps >= 0)  # never stops or reverses inside the eight
    assert tr.v_mps[len(tr.v_mps) // 2] > 0.4
    _check_limits(tr, limits)


def test_back_and_forth_returns(limits: dict[str, float]) -> None:
    tr = _plan(limits, {"back_and_forth": {"distance_m": 1.5, "repeats": 2}})
    assert tr.x_m.max() == pytest.approx(1.5, abs=1e-9)
    assert tr.x_m[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.abs(tr.yaw_rad).max() == 0.0


def test_wait_and_sequence(limits: dict[str, float]) -> None:
    tr = _plan(
        limits,
        {"wait": {"duration_s": 0.5}},
        {"straight": {"distance_m": 1.0}},
        {"spin": {"angle_rad": math.pi / 2}},
        {"straight": {"distance_m": 1.0}},
    )
    assert np.all(tr.x_m[: round(0.5 / DT)] == 0)
    assert tr.x_m[-1] == pytest.approx(1.0, abs=1e-9)
    assert tr.y_m[-1] == pytest.approx(1.0, abs=1e-9)
    assert tr.yaw_rad[-1] == pytest.approx(math.pi / 2, abs=1e-9)


def test_duration_pads_or_cuts(limits: dict[str, float]) -> None:
    m = load_motion({"limits": limits, "primitives": [{"straight": {"distance_m": 1.0}}]})
    length = motion_duration_s(m)
    assert length == pytest.approx(3.0, abs=2 * DT)
    default = plan_trajectory(m)
    assert default.duration_ns * 1e-9 == pytest.approx(length + 0.5, abs=2 * DT)
    long = plan_trajectory(m, duration_s=5.0)
    assert long.duration_ns == 5_000_000_000
    assert long.x_m[-1] == pytest.approx(1.0)
    short = plan_trajectory(m, duration_s=1.5)
    assert short.x_m[-1] == pytest.approx(0.5, abs=1e-3)  # half way, still moving
    assert short.v_mps[-1] > 0.4


def test_schedule_is_piecewise_linear(limits: dict[str, float]) -> None:
    rows = [[0.0, 0.0, 0.0], [1.0, 0.4, 0.0], [3.0, 0.4, 0.5], [4.0, 0.0, 0.0]]
    tr = plan_trajectory(load_motion({"limits": limits, "schedule": rows}))
    # area under piecewise-linear v: 0.2 + 0.8 + 0.2 ; under w: 0.5 + 0.25
    dist = np.sum(tr.v_mps) * DT
    assert dist == pytest.approx(1.2, abs=1e-9)
    assert tr.yaw_rad[-1] == pytest.approx(0.75, abs=1e-9)
    k = round(2.0 / DT)
    assert tr.v_mps[k] == pytest.approx(0.4, abs=1e-6)
    assert tr.w_radps[k] == pytest.approx(0.25, abs=1e-3)
    _check_limits(tr, limits)


def test_sample_interpolates(limits: dict[str, float]) -> None:
    tr = _plan(limits, {"straight": {"distance_m": 1.0}})
    # 1 s accelerating at 0.5 m/s^2 (0.25 m), then 0.5 m/s: x(1.75 s) = 0.625 m; between grid points too
    got = tr.sample(np.array([1_750_000_000, 1_750_500_000]))
    assert got[0, 0] == pytest.approx(0.625, abs=1e-9)
    assert got[1, 0] == pytest.approx(0.62525, abs=1e-9)
    assert np.all(got[:, 1:] == 0)
