"""Pose parameters a sensor cannot see (a 2D laser's z, roll, pitch): held, reported 'not_estimated'
with the reason, and not counted against the status."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calibtool.errors import SolverError
from calibtool.geometry import T_from_vec6, vec6_from_T, wrap_angle_rad
from calibtool.solver.calibration import calib_params
from calibtool.solver.solve import solve
from calibtool.solver.validate import validate_problem

from . import scenes

WHY = "a horizontal 2D scan sees no height or tilt"
HELD = {"z": WHY, "roll": WHY, "pitch": WHY}


def _problem(held: dict[str, str]):
    problem, truth = scenes.make_problem(
        {"fig8": scenes.figure_eight_and_spins()}, seed=3, sensor_names=("lidar",)
    )
    v = vec6_from_T(truth.T_base_sensor["lidar"])
    start = T_from_vec6(v + np.array([0.04, -0.03, 0.0, 0.0, 0.0, np.radians(2.0)]))  # x, y, yaw off
    sensor = replace(problem.sensors[0], T_base_sensor_init=start, held_pose_params=held)
    return replace(problem, sensors=(sensor,)), truth, start


@pytest.fixture(scope="module")
def held_run():
    problem, truth, start = _problem(HELD)
    return problem, truth, start, solve(problem)


def test_held_parameters_are_not_estimated_with_their_reason_and_stay_at_the_guess(held_run) -> None:
    _, _, start, out = held_run
    s = out.sensors["lidar"]
    assert {k: s.observability[k] for k in HELD} == dict.fromkeys(HELD, "not_estimated")
    assert s.not_estimated == HELD
    v, v0 = vec6_from_T(s.T_base_sensor), vec6_from_T(start)
    assert abs(v[2] - v0[2]) < 1e-4 and np.all(np.abs(wrap_angle_rad(v[3:5] - v0[3:5])) < 1e-4)
    assert not any(label.split(".")[1] in HELD for label in out.prior_dominated)


def test_the_free_parameters_are_recovered_and_the_status_stays_ok(held_run) -> None:
    _, truth, _, out = held_run
    assert out.status == "ok", out.message
    s = out.sensors["lidar"]
    err = vec6_from_T(s.T_base_sensor) - vec6_from_T(truth.T_base_sensor["lidar"])
    err[3:] = wrap_angle_rad(err[3:])
    for k, name in ((0, "x"), (1, "y"), (5, "yaw")):
        assert s.observability[name] == "observable"
        assert abs(err[k]) <= 3 * s.sigma[name] + 1e-9, (name, err[k], s.sigma[name])
    assert abs(err[0]) < 0.005 and abs(err[1]) < 0.005 and abs(err[5]) < np.radians(0.1)


def test_without_the_hold_the_same_parameters_are_estimated() -> None:
    problem, _, _ = _problem({})
    assert not any(p.fixed for p in calib_params(problem))
    held, _, _ = _problem(HELD)
    fixed = {p.name: p.reason for p in calib_params(held) if p.fixed}
    assert fixed == HELD


def test_a_held_name_that_is_no_pose_parameter_is_refused() -> None:
    problem, _, _ = _problem({"height": WHY})
    with pytest.raises(SolverError, match="held_pose_params"):
        validate_problem(problem)
