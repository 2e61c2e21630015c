"""plan-next from a solved run: the saved belief, predicted information, the plan, bad input, and
one closed loop (plan -> simulate -> solve both logs) whose realized sigmas match the predicted."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from calibtool.cli import app
from calibtool.config import config_from_dict
from calibtool.errors import PlanningError
from calibtool.pipeline.plan import START_ZONE_M, plan_next
from calibtool.pipeline.simulate import simulate
from calibtool.pipeline.solve import solve_logs
from calibtool.planning.belief import load_belief
from calibtool.planning.candidates import rollout
from calibtool.planning.grid import OccupancyGrid, clear_samples
from calibtool.planning.plan_file import read_plan_file
from calibtool.planning.predict import (
    DrivePath,
    MeasurementModel,
    calibration_covariance_user,
    extend,
    initial_state,
)
from calibtool.planning.search import Candidate, search
from calibtool.planning.settings import PlanningLimits
from calibtool.report import write_run_dir
from calibtool.sim.specs import StartPose

ROOT = Path(__file__).resolve().parents[2]
STRAIGHT = ROOT / "sample_logs" / "jeeves_room_straight"
SCENARIO = ROOT / "configs" / "sim" / "scenarios" / "jeeves_room_straight.yaml"  # the sample's recording


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The straight sample solved: lever arms and the angular scale undetermined."""
    out = tmp_path_factory.mktemp("plan") / "run"
    write_run_dir(solve_logs([STRAIGHT], config_from_dict({})), out, html=False)
    return out


def _sigma_of_result(run: Path) -> dict[str, float]:
    r = json.loads((run / "result.json").read_text())
    out = {f"{n}.{k}": v for n, s in r["sensors"].items() for k, v in s["sigma"].items()}
    out.update({f"odometry.{k}": v for k, v in r["odometry"]["sigma"].items()})
    return out


def _model(run: Path) -> MeasurementModel:
    from calibtool.config import load_config

    return MeasurementModel.of(load_belief(run), load_config(run / "config.yaml"))


def _path(model: MeasurementModel, items: list[dict]) -> DrivePath:
    T = model.log.T_odom_last
    ro = rollout(T[:2, 3], float(np.arctan2(T[1, 0], T[0, 0])), items, PlanningLimits(), 0.05)
    return DrivePath(ro.t_s, ro.xy_m, ro.yaw_rad)


def test_belief_holds_the_solve_posterior(straight_run: Path) -> None:
    b = load_belief(straight_run)
    sigma = dict(zip(b.param_labels, b.sigma_user, strict=True))
    assert sigma == pytest.approx(_sigma_of_result(straight_run), rel=1e-9)
    # the joint marginal of the calibration, through the user Jacobian, gives the same sigmas
    c = b.n_calib
    cov = b.user_from_tangent @ b.covariance[:c, :c] @ b.user_from_tangent.T
    assert np.sqrt(np.diag(cov)) == pytest.approx(b.sigma_user, rel=1e-6)
    assert b.information @ b.covariance == pytest.approx(np.eye(len(b.covariance)), abs=1e-6)
    assert np.all(np.diag(b.prior_information) > 0)  # the priors, apart from the data
    log = b.logs[-1]
    assert len(log.landmark_ids) >= 4 and len(log.extent_xyz) > 100 and log.landmark_is_floor.any()
    cells = set(np.unique(log.grid.cells).tolist())
    assert cells == {-1, 0, 1}  # unknown, free and occupied cells
    # every occupied cell has its top (the room's walls are taller than the band: +inf), no other
    occ = log.grid.cells == 1
    assert log.grid.top_z_m is not None and not np.isnan(log.grid.top_z_m[occ]).any()
    assert np.isnan(log.grid.top_z_m[~occ]).all() and np.isinf(log.grid.top_z_m[occ]).mean() > 0.5


def test_prediction_follows_observability(straight_run: Path) -> None:
    """A spin determines the lever arms a straight log left open; a straight drive does not."""
    model = _model(straight_run)
    b = model.belief
    x = b.param_labels.index("re05.x")
    now = b.sigma_user[x]
    root = initial_state(model)
    assert np.sqrt(np.diag(calibration_covariance_user(model, root))) == pytest.approx(b.sigma_user, rel=1e-6)
    spin = extend(model, root, _path(model, [{"spin": {"angle_rad": np.pi}}]))
    straight = extend(model, root, _path(model, [{"straight": {"distance_m": 0.5}}]))
    s_spin = np.sqrt(np.diag(calibration_covariance_user(model, spin)))
    s_straight = np.sqrt(np.diag(calibration_covariance_user(model, straight)))
    assert s_spin[x] < 0.1 * now
    assert s_straight[x] > 0.9 * now
    assert np.all(s_spin <= b.sigma_user * (1 + 1e-9))  # information only adds
    assert spin.n_planes > 10 and spin.t_end_s > 1.0


def test_plan_stays_in_mapped_free_space(straight_run: Path, tmp_path: Path) -> None:
    outcome = plan_next(straight_run, horizon=2)
    plan = outcome.plan
    assert plan.status == "plan" and outcome.candidates >= 20
    assert outcome.rollout is not None
    assert clear_samples(outcome.grid, outcome.rollout.xy_m, 0.35, 0.10).all()
    now, then = plan.current.labels(), plan.predicted.labels()
    assert all(then[k] <= now[k] * (1 + 1e-9) for k in now)
    assert then["re05.x"] < 0.2 * now["re05.x"]
    ends = [s.end_s for s in plan.steps]
    assert ends == sorted(ends) and ends[-1] == pytest.approx(plan.duration_s)
    out = tmp_path / "PLAN.yaml"
    from calibtool.planning.plan_file import write_plan_file

    write_plan_file(out, plan)
    assert read_plan_file(out).motion_spec().primitives


def test_search_outcomes_converged_and_no_gain(straight_run: Path) -> None:
    model = _model(straight_run)
    b = model.belief
    wide = dataclasses.replace(model, belief=dataclasses.replace(b, tolerances=b.tolerances * 1e4))
    done = search(
        wide, lambda T, t: [], cost="worst", horizon=2, beam_width=2, budget_s=60, time_weight_per_s=0
    )
    assert done.status == "converged" and done.evaluated == 0
    stuck = search(
        model, lambda T, t: [], cost="worst", horizon=2, beam_width=2, budget_s=60, time_weight_per_s=0
    )
    assert stuck.status == "no_gain"
    # a drive that sees nothing new (standing still in place) adds no information either
    still = Candidate(
        "wait", ({"wait": {"duration_s": 1.0}},), _path(model, [{"wait": {"duration_s": 1.0}}]), 0.0
    )
    res = search(
        model, lambda T, t: [still], cost="det", horizon=1, beam_width=1, budget_s=60, time_weight_per_s=0
    )
    assert res.status in ("no_gain", "plan") and res.evaluated == 1


def test_bad_input_one_line_errors(straight_run: Path, tmp_path: Path) -> None:
    no_belief = tmp_path / "no_belief"
    shutil.copytree(straight_run, no_belief)
    (no_belief / "belief.npz").unlink()
    with pytest.raises(PlanningError, match=r"holds no belief\.npz"):
        plan_next(no_belief)
    failed = tmp_path / "failed"
    shutil.copytree(straight_run, failed)
    r = json.loads((failed / "result.json").read_text())
    r["status"] = "failed"
    (failed / "result.json").write_text(json.dumps(r))
    with pytest.raises(PlanningError, match="failed"):
        plan_next(failed)
    wide = tmp_path / "wide.yaml"
    wide.write_text(yaml.safe_dump({"planning": {"footprint_radius_m": 6.0}}))
    with pytest.raises(PlanningError, match="free space"):
        plan_next(straight_run, config=wide)
    with pytest.raises(PlanningError, match="unknown cost"):
        plan_next(straight_run, cost="fastest")
    slow = tmp_path / "slow.yaml"
    slow.write_text(yaml.safe_dump({"planning": {"limits": {"a_max_mps2": 1e-4, "alpha_max_radps2": 1e-4}}}))
    with pytest.raises(PlanningError, match="no primitive fits"):
        plan_next(straight_run, config=slow)
    runner = CliRunner()
    res = runner.invoke(app, ["plan-next", str(no_belief), "--out", str(tmp_path / "p.yaml")])
    assert res.exit_code == 8 and "belief.npz" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "p.yaml").exists()
    # an --out in a directory that does not exist: said before the search, nothing written
    res = runner.invoke(app, ["plan-next", str(straight_run), "--out", str(tmp_path / "nowhere" / "p.yaml")])
    assert res.exit_code == 5 and "nowhere for p.yaml does not exist; create it first" in res.output
    assert "candidates" not in res.output and not (tmp_path / "nowhere").exists()


def test_a_start_closer_than_the_clearance_leaves_in_place(straight_run: Path, tmp_path: Path) -> None:
    """The robot stopped with less free space than plans keep (but more than its footprint): it may
    turn where it stands or leave with the margin it has, and what leaves the start zone keeps the
    full clearance."""
    tight = tmp_path / "tight.yaml"
    tight.write_text(yaml.safe_dump({"planning": {"clearance_m": 1.5}}))  # start has ~1.6 m
    outcome = plan_next(straight_run, config=tight, horizon=1)
    assert outcome.plan.status == "plan"
    assert outcome.rollout is not None
    log = load_belief(straight_run).logs[-1]
    grid = OccupancyGrid(
        np.asarray(log.grid.origin_xy_m, float), float(log.grid.resolution_m), log.grid.cells
    )
    xy = outcome.rollout.xy_m
    assert not clear_samples(grid, xy[:1], 0.35, 1.5).any()  # the start lacks the clearance
    far = np.hypot(*(xy - xy[0]).T) >= START_ZONE_M
    assert clear_samples(grid, xy[far], 0.35, 1.5).all()
    assert clear_samples(grid, xy[~far], 0.35, 0.0).all()


def test_cli_writes_plan_and_figure(straight_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "PLAN.yaml"
    res = CliRunner().invoke(app, ["plan-next", str(straight_run), "--out", str(out), "--horizon", "1", "-q"])
    assert res.exit_code == 0, res.output
    assert out.is_file() and (tmp_path / "plan.png").stat().st_size > 10_000
    assert read_plan_file(out).status == "plan"


def test_closed_loop_realized_sigma_matches_prediction(straight_run: Path, tmp_path: Path) -> None:
    """Drive the plan in the same world from the true stop pose, solve both logs: the realized
    sigmas are the predicted ones within 0.7-1.4 for most parameters."""
    outcome = plan_next(straight_run, horizon=1)
    plan_path = tmp_path / "PLAN.yaml"
    from calibtool.planning.plan_file import write_plan_file

    write_plan_file(plan_path, outcome.plan)
    # the straight sample returns to where its scenario started it; drive on from there with its robot
    scenario = yaml.safe_load(SCENARIO.read_text())
    truth = np.loadtxt(STRAIGHT.with_name("jeeves_room_straight.trajectory.tum"))[-1]
    assert abs(truth[1]) < 0.01 and abs(truth[2]) < 0.01
    log = tmp_path / "next"
    simulate(
        scenario["world"],
        scenario["robot"],
        str(plan_path),
        log,
        seed=11,
        start_pose=StartPose(**scenario["start_pose"]),
        robot_overrides=scenario["robot_overrides"],
    )
    run2 = tmp_path / "run2"
    write_run_dir(solve_logs([STRAIGHT, log], config_from_dict({})), run2, html=False)
    realized = _sigma_of_result(run2)
    predicted = outcome.plan.predicted.labels()
    ratio = np.array([predicted[k] / realized[k] for k in predicted])
    assert np.mean((ratio >= 0.7) & (ratio <= 1.4)) >= 0.8, dict(zip(predicted, ratio.round(2), strict=True))
    # the run of both logs plans again (a belief with two logs, their own landmarks each)
    again = plan_next(run2, horizon=1)
    assert again.plan.start.log == "next" and again.plan.status in ("plan", "converged", "no_gain")


def test_occupancy_grid_type_roundtrip(straight_run: Path) -> None:
    g = load_belief(straight_run).logs[-1].grid
    grid = OccupancyGrid(np.asarray(g.origin_xy_m, float), float(g.resolution_m), g.cells, g.top_z_m)
    back = OccupancyGrid.from_arrays(grid.to_arrays())
    assert back.cells.shape == g.cells.shape
    assert np.array_equal(back.top_z_m, g.top_z_m, equal_nan=True)


def test_a_widened_noise_model_widens_the_prediction_the_same(straight_run: Path) -> None:
    """A group the solve widened to its residuals (solver.noise_fit) is predicted widened too."""
    model = _model(straight_run)
    b = model.belief
    assert b.noise_scale == {}  # the simulated log's residuals are within their models
    wide_b = dataclasses.replace(b, noise_scale={f"plane:{s.name}": (4.0, 4.0, 4.0) for s in b.sensors})
    wide = MeasurementModel.of(wide_b, model.cfg)
    spin = [{"spin": {"angle_rad": np.pi}}]
    s_model = np.sqrt(
        np.diag(calibration_covariance_user(model, extend(model, initial_state(model), _path(model, spin))))
    )
    s_wide = np.sqrt(
        np.diag(calibration_covariance_user(wide, extend(wide, initial_state(wide), _path(wide, spin))))
    )
    x = b.param_labels.index("re05.x")
    assert s_wide[x] > 1.5 * s_model[x]  # the lever arm the spin determines, from planes 4x noisier
    assert np.all(s_wide >= s_model * (1 - 1e-9))


def test_a_worst_parameter_nothing_can_move_does_not_hide_the_gain_on_the_others(straight_run: Path) -> None:
    """The linear scale wanted to 1e-9: a spin in place cannot move it, so the `worst` cost hardly
    falls, but the spin still determines the lever arms the straight log left open."""
    model = _model(straight_run)
    b = model.belief
    z = b.param_labels.index("odometry.linear_scale")
    tol = b.tolerances.copy()
    tol[z] = 1e-9
    tight = dataclasses.replace(model, belief=dataclasses.replace(b, tolerances=tol))
    spin = Candidate(
        "spin +180°", ({"spin": {"angle_rad": np.pi}},), _path(model, [{"spin": {"angle_rad": np.pi}}]), 0.0
    )
    res = search(
        tight, lambda T, t: [spin], cost="worst", horizon=1, beam_width=1, budget_s=60, time_weight_per_s=0
    )
    ratio = res.best.sigma_user / res.root.sigma_user
    assert ratio[z] > 0.99  # the worst parameter: no drive here moves it
    assert ratio[b.param_labels.index("re05.x")] < 0.1
    assert res.status == "plan" and res.best.labels == ("spin +180°",)


def test_a_stop_ratio_below_one_keeps_planning_where_the_tolerances_are_just_met(straight_run: Path) -> None:
    model = _model(straight_run)
    b = model.belief
    # tolerances at 1.2 times the current sigmas: converged as the issue defines it ...
    est = b.estimated
    at = dataclasses.replace(
        model, belief=dataclasses.replace(b, tolerances=np.where(est, 1.2 * b.sigma_user, b.tolerances))
    )
    spin = Candidate(
        "spin", ({"spin": {"angle_rad": 1.57}},), _path(model, [{"spin": {"angle_rad": 1.57}}]), 0.0
    )
    kw = dict(cost="worst", horizon=1, beam_width=1, budget_s=60, time_weight_per_s=0)
    assert search(at, lambda T, t: [spin], **kw).status == "converged"
    # ... but not within half of them, with a margin for the true error
    tight = search(at, lambda T, t: [spin], stop_sigma_ratio=0.5, **kw)
    assert tight.status in ("plan", "no_gain") and tight.evaluated == 1


def test_the_stop_pose_is_where_the_wheels_ended_not_the_last_keyframe() -> None:
    """The last keyframe may come a second before the drive ends; the robot turned on after it."""
    from types import SimpleNamespace

    from calibtool.geometry import T_from_vec6
    from calibtool.pipeline.belief import stop_pose
    from calibtool.pipeline.measure import WheelOdometry

    t = np.arange(0, 21) * 100_000_000  # 2 s of odometry at 10 Hz
    yaw = np.where(t <= 1_000_000_000, 0.0, 0.3 * (t - 1e9) / 1e9)  # turns 0.3 rad in the last second
    T_odo = np.stack([T_from_vec6([0.1 * k, 0, 0, 0, 0, y]) for k, y in enumerate(yaw)])
    m = SimpleNamespace(odometry=WheelOdometry(t.astype(np.int64), T_odo, None))
    T_kf = T_from_vec6([5.0, 2.0, 0.0, 0.0, 0.0, 1.0])  # the solve's pose of the keyframe at 1 s
    T_stop, t_stop = stop_pose(m, T_kf, 1_000_000_000)  # type: ignore[arg-type]
    assert t_stop == int(t[-1])
    assert np.arctan2(T_stop[1, 0], T_stop[0, 0]) == pytest.approx(1.3, abs=1e-6)
    # the wheels' motion after the keyframe, turned into the solve's frame
    d = np.linalg.inv(T_odo[10]) @ T_odo[-1]
    np.testing.assert_allclose(T_stop, T_kf @ d, atol=1e-9)
    # a log that ends on its last keyframe keeps it
    same, t_same = stop_pose(m, T_kf, int(t[-1]))  # type: ignore[arg-type]
    assert t_same == int(t[-1]) and np.array_equal(same, T_kf)
