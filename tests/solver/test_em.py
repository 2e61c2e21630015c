"""EM refinement: a toy re-association callback repairs a deliberately wrong initial association."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from calibtool.geometry import pose_error
from calibtool.solver.calibration import calib_params
from calibtool.solver.problem import Association, CalibProblem, LandmarkInit, PlaneMeasurement
from calibtool.solver.results import SolveOutput
from calibtool.solver.settings import EMSettings, RobustKernel, SolverConfig
from calibtool.solver.solve import (
    _EMState,
    _settle_cycle,
    association_fingerprint,
    count_association_changes,
    solve,
    solve_em,
)

from . import scenes

WRONG_FROM, WRONG_TO = 2, 6  # wall x = -4 (normal +x) mislabelled as the box face (normal (1, 1, 0)/sqrt 2)


def _corrupt(problem: CalibProblem) -> tuple[CalibProblem, int]:
    planes, n_bad = [], 0
    for p in problem.planes:
        if p.sensor == "lidar" and p.landmark == WRONG_FROM and p.pose_index % 4 == 0:
            p = replace(p, landmark=WRONG_TO)
            n_bad += 1
        planes.append(p)
    return replace(problem, planes=tuple(planes)), n_bad


def _nearest_landmark(p: PlaneMeasurement, out: SolveOutput) -> int:
    """Landmark of the log closest to the measured plane mapped into odom by the current estimate."""
    T_odom_sensor = out.trajectories[p.log].T_odom_base[p.pose_index] @ out.sensors[p.sensor].T_base_sensor
    R, t = T_odom_sensor[:3, :3], T_odom_sensor[:3, 3]
    n_w = R @ p.coeffs[:3]
    d_w = p.coeffs[3] - n_w @ t
    costs = {
        j: np.arccos(np.clip(n_w @ c[:3], -1, 1)) / 0.05 + abs(d_w - c[3]) / 0.1
        for j, c in out.trajectories[p.log].landmarks.items()
    }
    return min(costs, key=costs.__getitem__)


def _make_reassociate(planes: tuple[PlaneMeasurement, ...], floor_ids: set[int]):  # type: ignore[no-untyped-def]
    calls: list[int] = []

    def reassociate(out: SolveOutput) -> Association:
        calls.append(1)
        new = tuple(replace(p, landmark=_nearest_landmark(p, out)) for p in planes)
        lms = {
            (log, j): LandmarkInit(j, c, j in floor_ids)
            for log, t in out.trajectories.items()
            for j, c in t.landmarks.items()
        }
        return Association(new, lms)

    return reassociate, calls


def _worst_error(out: SolveOutput, truth: scenes.Truth) -> tuple[float, float]:
    errs = [pose_error(out.sensors[n].T_base_sensor, T) for n, T in truth.T_base_sensor.items()]
    return max(e[0] for e in errs), max(e[1] for e in errs)


def test_em_repairs_a_wrong_association() -> None:
    """Without a robust kernel the wrong association biases the first M-step by centimetres; the
    E-step re-associates under the current calibration and the next M-step lands on the truth."""
    cfg = SolverConfig(robust=RobustKernel(kind="none"))
    clean, truth = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=6, settings=cfg)
    problem, n_bad = _corrupt(clean)
    assert n_bad > 20
    first_dt, _ = _worst_error(solve(problem), truth)
    assert first_dt > 0.01
    reassociate, calls = _make_reassociate(problem.planes, {0})
    out = solve_em(problem, reassociate)
    assert out.status == "ok", out.message
    em_steps = [c for c in out.convergence if c.kind == "em"]
    assert em_steps[1].association_changes == n_bad and em_steps[1].param_change > 1.0
    assert em_steps[-1].association_changes == 0 and em_steps[-1].param_change < 0.1
    assert len(calls) == len(em_steps) - 1
    final = _make_reassociate(problem.planes, {0})[0](out)
    assert count_association_changes(clean.planes, final.planes) == 0
    dt, dr = _worst_error(out, truth)
    assert dt < 0.005 and dr < np.radians(0.1), (dt, np.degrees(dr))


def _corrupt_every(problem: CalibProblem, phase: int) -> CalibProblem:
    """``problem`` with the lidar's observations of WRONG_FROM at poses ``phase`` mod 4 mislabelled."""
    planes = [
        replace(p, landmark=WRONG_TO)
        if p.sensor == "lidar" and p.landmark == WRONG_FROM and p.pose_index % 4 == phase
        else p
        for p in problem.planes
    ]
    return replace(problem, planes=tuple(planes))


def test_em_that_does_not_settle_is_judged_over_its_last_rounds() -> None:
    """A callback that returns a new association every round never converges: EM stops at its round
    limit and keeps the lowest-cost of its last rounds, with no raise and not 'failed'."""
    problem, _ = scenes.make_problem({"spin": [(0.0, 0.8, 4.0)]}, seed=7, sensor_names=("lidar",))
    phases = iter(range(1, 4))

    def drift(out: SolveOutput) -> Association:
        return Association(_corrupt_every(problem, next(phases)).planes, problem.landmarks)

    out = solve_em(problem, drift, EMSettings(max_iterations=3))
    assert out.status != "failed"
    assert "EM did not settle in 3 rounds" in out.message and "last 2 rounds 2-3" in out.message
    assert [c.association_changes > 0 for c in out.convergence if c.kind == "em"] == [False, True, True, True]
    assert out.diagnostics["em_unsettled_rounds"] == 2.0 and "em_cycle_length" not in out.diagnostics


def test_em_rounds_that_disagree_by_more_than_a_tolerance_make_those_parameters_weak() -> None:
    """Without a robust kernel each round's different wrong labels move the lidar by centimetres:
    the parameters the last rounds disagree on are judged at most weak, so the status is not ok."""
    cfg = SolverConfig(robust=RobustKernel(kind="none"))
    problem, _ = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=6, settings=cfg)
    assert solve(problem).status == "ok"
    phases = iter(range(4))

    def drift(out: SolveOutput) -> Association:
        return Association(_corrupt_every(problem, next(phases)).planes, problem.landmarks)

    out = solve_em(problem, drift, EMSettings(max_iterations=3))
    assert out.status == "degenerate", out.message
    named = [p for p in out.calib_param_names if f" {p} (" in out.message]
    assert named and "judged at most weak" in out.message and "include half that spread" in out.message
    tol = {p.label: p.tolerance for p in calib_params(problem)}
    for label in named:
        owner, name = label.split(".")
        sol = out.odometry if owner == "odometry" else out.sensors[owner]
        assert sol.observability[name] in ("weak", "unobservable"), label
        spread = float(re.search(re.escape(label) + r" \(([0-9.e+-]+) tolerances\)", out.message).group(1))
        assert sol.sigma[name] >= 0.5 * spread * tol[label] * 0.999, label  # the spread is in the sigma
        k = out.calib_param_names.index(label)
        assert np.sqrt(out.calib_covariance[k, k]) == pytest.approx(sol.sigma[name], rel=1e-9)


def _alternating(problem: CalibProblem, other: CalibProblem):  # type: ignore[no-untyped-def]
    """A callback returning ``other``'s association, then ``problem``'s, then ``other``'s, ..."""
    rounds = [problem.planes, other.planes]
    calls: list[int] = []

    def flip(out: SolveOutput) -> Association:
        calls.append(1)
        rounds.reverse()
        return Association(rounds[0], problem.landmarks)

    return flip, calls


def test_em_settles_a_two_state_cycle_at_its_lowest_cost() -> None:
    """E-steps alternating between two associations: EM stops when the first comes back (round 2),
    well before its round limit, keeps the lower-cost state and says so. Without a robust kernel the
    two states differ by centimetres: the parameters the wrong labels pull on are judged at most
    'weak' and named in the message, which makes the kept 'ok' state 'degenerate'."""
    cfg = SolverConfig(robust=RobustKernel(kind="none"))
    problem, _ = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=6, settings=cfg)
    bad, n_bad = _corrupt(problem)
    flip, calls = _alternating(problem, bad)
    out = solve_em(problem, flip, EMSettings(max_iterations=10))
    em_steps = [c for c in out.convergence if c.kind == "em"]
    assert len(calls) == 2 and len(em_steps) == 3
    assert [c.association_changes for c in em_steps] == [0, n_bad, n_bad]
    assert out.diagnostics["em_cycle_length"] == 2.0
    assert "EM settled a cycle of length 2" in out.message and "rounds 0, 1" in out.message
    first, corrupted = solve(problem), solve(bad)
    assert first.final_cost < corrupted.final_cost
    assert out.final_cost == pytest.approx(first.final_cost, rel=1e-6)  # the correct labels cost less
    assert first.status == "ok" and out.status == "degenerate"  # a weak parameter is never under ok
    named = [p for p in out.calib_param_names if f" {p} (" in out.message]
    assert named, out.message
    for label in named:
        owner, name = label.split(".")
        verdicts = out.odometry.observability if owner == "odometry" else out.sensors[owner].observability
        assert verdicts[name] in ("weak", "unobservable"), label
    assert any(first.sensors[o].observability[n] == "observable" for o, n in (x.split(".") for x in named))


def test_settling_a_cycle_keeps_the_lowest_cost_and_the_latest_on_a_tie() -> None:
    problem, _ = scenes.make_problem({"spin": [(0.0, 0.8, 4.0)]}, seed=7, sensor_names=("lidar",))
    base = solve(problem)
    params = calib_params(problem)
    fp = association_fingerprint(problem.planes)

    def state(k: int, cost: float) -> _EMState:
        return _EMState(k, fp, replace(base, final_cost=cost, diagnostics={"round": float(k)}))

    for costs, kept in (([5.0, 3.0, 4.0], 1), ([2.0, 3.0, 2.0], 2), ([4.0, 4.0], 1)):
        cycle = [state(k, c) for k, c in enumerate(costs)]
        out = _settle_cycle(cycle, params, [], len(costs), 7)
        assert out.diagnostics["round"] == kept and out.final_cost == costs[kept]
        assert f"kept round {kept}" in out.message and f"length {len(costs)}" in out.message
        assert out.convergence[-1].association_changes == 7 and out.convergence[-1].param_change == 0.0
        assert "differ by more than the tolerance" not in out.message  # identical states
        assert out.sensors["lidar"].observability == base.sensors["lidar"].observability


def test_count_association_changes() -> None:
    problem, _ = scenes.make_problem({"spin": [(0.0, 0.8, 3.0)]}, seed=1, sensor_names=("lidar",))
    bad, n_bad = _corrupt(replace(problem, planes=problem.planes))
    assert count_association_changes(problem.planes, bad.planes) == n_bad > 0
    assert count_association_changes(problem.planes, problem.planes[1:]) == 1


def test_association_changes_and_fingerprints_ignore_the_landmark_numbering() -> None:
    problem, _ = scenes.make_problem({"spin": [(0.0, 0.8, 4.0)]}, seed=7, sensor_names=("lidar",))
    planes = problem.planes
    renumbered = tuple(replace(p, landmark=p.landmark + 100) for p in planes)
    assert count_association_changes(planes, renumbered) == 0
    assert association_fingerprint(planes) == association_fingerprint(renumbered)
    ids = sorted({p.landmark for p in planes})
    a, b = ids[0], ids[1]
    n_b = sum(p.landmark == b for p in planes)
    merged = tuple(replace(p, landmark=a) if p.landmark == b else p for p in planes)  # b joins a
    assert count_association_changes(planes, merged) == n_b
    assert association_fingerprint(planes) != association_fingerprint(merged)
    one = next(k for k, p in enumerate(planes) if p.landmark == a)
    moved = tuple(replace(p, landmark=b) if k == one else p for k, p in enumerate(planes))
    assert count_association_changes(planes, moved) == 1
    assert count_association_changes(planes, planes[:-1]) == 1  # a measurement dropped
