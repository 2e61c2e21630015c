"""Recovery of known extrinsics and odometry bias from synthetic scenes, and honest degeneracy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calibtool.geometry import PARAM_NAMES_6DOF, T_from_vec6, pose_error, vec6_from_T, wrap_angle_rad
from calibtool.solver.problem import CalibProblem
from calibtool.solver.results import SolveOutput
from calibtool.solver.settings import OptimizerSettings, SolverConfig
from calibtool.solver.solve import solve

from . import scenes
from .scenes import Truth

TOL_T_M, TOL_R_RAD = 0.005, np.radians(0.1)
SPIN = [(0.0, 0.8, 8.0), (0.0, -0.8, 8.0)]


def _extrinsic_errors(out: SolveOutput, truth: Truth, name: str) -> np.ndarray:
    """(6,) estimate - truth in x y z roll pitch yaw (angles wrapped)."""
    e = vec6_from_T(out.sensors[name].T_base_sensor) - vec6_from_T(truth.T_base_sensor[name])
    e[3:] = wrap_angle_rad(e[3:])
    return e


def _assert_truth_within_3_sigma(out: SolveOutput, truth: Truth) -> None:
    for name, est in out.sensors.items():
        sigma = np.array([est.sigma[p] for p in PARAM_NAMES_6DOF])
        z = np.abs(_extrinsic_errors(out, truth, name)) / sigma
        assert np.all(z < 3.0), f"{name}: |error| / sigma = {np.round(z, 2)}"
    odo = out.odometry
    z = np.abs(np.array(list(odo.params.values())) - truth.omega) / np.array(list(odo.sigma.values()))
    assert np.all(z < 3.0), f"odometry: |error| / sigma = {np.round(z, 2)}"


@pytest.fixture(scope="module")
def figure_eight() -> tuple[CalibProblem, Truth, SolveOutput]:
    problem, truth = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=0)
    return problem, truth, solve(problem)


def test_start_is_far_from_truth(figure_eight: tuple[CalibProblem, Truth, SolveOutput]) -> None:
    problem, truth, _ = figure_eight
    for s in problem.sensors:
        dt, dr = pose_error(s.T_base_sensor_init, truth.T_base_sensor[s.name])
        assert dt == pytest.approx(0.2) and dr == pytest.approx(np.radians(10))


def test_figure_eight_recovers_every_extrinsic_within_tolerance(
    figure_eight: tuple[CalibProblem, Truth, SolveOutput],
) -> None:
    _, truth, out = figure_eight
    assert out.status == "ok", out.message
    for name in truth.T_base_sensor:
        e = _extrinsic_errors(out, truth, name)
        assert np.all(np.abs(e[:3]) < TOL_T_M), f"{name} translation error {e[:3]}"
        assert np.all(np.abs(e[3:]) < TOL_R_RAD), f"{name} rotation error {np.degrees(e[3:])} deg"
        assert set(out.sensors[name].observability.values()) == {"observable"}
    _assert_truth_within_3_sigma(out, truth)


def test_figure_eight_recovers_odometry_scales(figure_eight: tuple[CalibProblem, Truth, SolveOutput]) -> None:
    _, truth, out = figure_eight
    scales = np.array([out.odometry.params["linear_scale"], out.odometry.params["angular_scale"]])
    assert np.all(np.abs(scales / truth.omega[:2] - 1) < 0.002), scales
    assert abs(out.odometry.params["curvature_radpm"] - truth.omega[2]) < 0.0005
    assert set(out.odometry.observability.values()) == {"observable"}
    assert out.unobservable_directions == ()


def test_output_carries_poses_landmarks_residuals_and_trace(
    figure_eight: tuple[CalibProblem, Truth, SolveOutput],
) -> None:
    problem, truth, out = figure_eight
    traj = out.trajectories["fig8"]
    assert traj.T_odom_base.shape == (problem.trajectories[0].n_poses, 4, 4)
    pos_err = np.linalg.norm(traj.T_odom_base[:, :3, 3] - truth.T_odom_base["fig8"][:, :3, 3], axis=1)
    assert pos_err.max() < 0.01
    floor = traj.landmarks[0]
    assert np.allclose(floor, [0, 0, 1, 0], atol=2e-3)
    assert out.residuals["plane:kinect"].raw.shape[1] == 3
    assert len(out.residuals["plane:lidar"].rows) == sum(p.sensor == "lidar" for p in problem.planes)
    assert out.convergence[0].cost > 20 * out.final_cost  # the Cauchy kernel compresses the start cost
    assert out.convergence[-1].param_change < 0.1
    cov = out.sensors["kinect"].covariance
    assert cov.shape == (6, 6) and np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_diff_drive_model_recovers_wheel_geometry() -> None:
    problem, truth = scenes.make_problem(
        {"fig8": scenes.figure_eight_and_spins()}, model="diff_drive", seed=3
    )
    out = solve(problem)
    assert out.status == "ok", out.message
    est = np.array([out.odometry.params[n] for n in problem.odometry.param_names])
    assert np.all(np.abs(est - truth.omega) < 0.0005), est - truth.omega
    _assert_truth_within_3_sigma(out, truth)


def test_straight_line_flags_the_lever_arm_and_turning_scale() -> None:
    problem, truth = scenes.make_problem({"line": scenes.straight_back_and_forth()}, seed=2)
    out = solve(problem)
    assert out.status == "degenerate"
    for name, est in out.sensors.items():
        assert est.observability["x"] != "observable" and est.observability["y"] != "observable", name
        assert est.observability["z"] == "observable"
    assert out.odometry.observability["angular_scale"] in ("weak", "unobservable")  # no turn to see it
    assert any("x/y" in d and "curvatures" in d for d in out.unobservable_directions)
    _assert_truth_within_3_sigma(out, truth)


def test_two_degenerate_logs_together_calibrate_the_shared_parameters() -> None:
    """A straight log and a spin log are each degenerate; sharing extrinsics and bias, they are not."""
    programs = {"line": scenes.straight_back_and_forth(), "spin": SPIN}
    problem, truth = scenes.make_problem(programs, seed=2)
    out = solve(problem)
    assert out.status == "ok", out.message
    assert set(out.trajectories) == {"line", "spin"}
    for name in truth.T_base_sensor:
        e = _extrinsic_errors(out, truth, name)
        assert np.all(np.abs(e[:3]) < TOL_T_M) and np.all(np.abs(e[3:]) < TOL_R_RAD), (name, e)
    est = np.array(list(out.odometry.params.values()))
    assert np.all(np.abs(est[:2] / truth.omega[:2] - 1) < 0.002)
    assert abs(est[2] - truth.omega[2]) < 0.001
    _assert_truth_within_3_sigma(out, truth)
    spin_only, _ = scenes.make_problem({"spin": SPIN}, seed=2)
    alone = solve(spin_only)
    assert alone.status == "degenerate"
    assert alone.odometry.observability["linear_scale"] in ("weak", "unobservable")  # spins drive nowhere


def test_sensor_without_measurements_is_decided_by_its_prior() -> None:
    problem, _ = scenes.make_problem({"spin": SPIN}, seed=4)
    planes = tuple(p for p in problem.planes if p.sensor != "xtion")
    out = solve(replace(problem, planes=planes))
    assert out.status == "degenerate"
    assert set(out.sensors["xtion"].observability.values()) == {"unobservable"}
    assert out.sensors["xtion"].sigma["x"] == pytest.approx(0.2, rel=1e-3)
    assert "xtion" in out.message


def test_numerical_failure_reports_failed_without_raising(monkeypatch: pytest.MonkeyPatch) -> None:
    import calibtool.solver.solve as solve_module

    def broken(*args: object) -> None:
        raise RuntimeError("Indeterminate linear system detected while working near variable\n7")

    monkeypatch.setattr(solve_module, "calibration_information", broken)
    problem, _ = scenes.make_problem({"spin": SPIN}, seed=5, sensor_names=("lidar",))
    out = solve(problem)
    assert out.status == "failed" and out.message.startswith("marginal covariance failed: Indeterminate")
    assert "\n" not in out.message and np.isnan(out.sensors["lidar"].covariance).all()


def test_iteration_budget_exhausted_reports_failed() -> None:
    cfg = SolverConfig(optimizer=OptimizerSettings(max_iterations=1))
    problem, _ = scenes.make_problem({"spin": SPIN}, seed=5, settings=cfg)
    out = solve(problem)
    assert out.status == "failed" and "did not converge" in out.message
    assert len(out.convergence) == 2


def test_the_cauchy_kernel_converges_from_30_cm_and_17_degrees_off() -> None:
    """Far from the solution the redescending kernel gives most plane residuals little weight; the
    weak remaining pull and the odometry still bring the extrinsics home."""
    problem, truth = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=6)
    assert problem.settings.robust.kind == "cauchy"
    far = replace(
        problem,
        sensors=tuple(
            replace(s, T_base_sensor_init=s.T_base_sensor_init @ T_from_vec6([0.3, -0.2, 0.0, 0.0, 0.0, 0.3]))
            for s in problem.sensors
        ),
    )
    out = solve(far)
    assert out.status == "ok", out.message
    for name, s in out.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.T_base_sensor[name])
        assert dt < 0.005 and dr < np.radians(0.1), (name, dt, np.degrees(dr))


def _overconfident_odometry(noise_fit: bool) -> tuple[CalibProblem, Truth]:
    """The figure-eight with the wheel odometry claiming sigmas 10 times too small."""
    settings = SolverConfig.model_validate({"noise_fit": {"use": noise_fit}})
    problem, truth = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=0, settings=settings)
    trajs = tuple(replace(t, odom_sigmas=np.asarray(t.odom_sigmas) / 10.0) for t in problem.trajectories)
    return replace(problem, trajectories=trajs), truth


def _odometry_z(out: SolveOutput, truth: Truth) -> np.ndarray:
    odo = out.odometry
    return np.abs(np.array(list(odo.params.values())) - truth.omega) / np.array(list(odo.sigma.values()))


def test_plane_noise_narrower_than_the_residuals_is_widened_by_the_right_factor() -> None:
    settings = SolverConfig.model_validate(
        {"plane_noise": {"floor_normal_rad": 1e-7, "floor_distance_m": 1e-7}}
    )
    problem, truth = scenes.make_problem({"fig8": scenes.figure_eight_and_spins()}, seed=0, settings=settings)
    planes = tuple(replace(p, covariance=p.covariance / 25.0) for p in problem.planes)  # sigmas 5x too small
    out = solve(replace(problem, planes=planes))
    for sensor in ("lidar", "kinect", "xtion"):
        scale = np.asarray(out.noise_scale[f"plane:{sensor}"])
        assert np.all((scale > 3.5) & (scale < 6.5)), (sensor, scale)
    assert "odometry" not in out.noise_scale  # its model is right: left as it is
    assert out.status == "ok", out.message
    _assert_truth_within_3_sigma(out, truth)


def test_odometry_heading_noise_narrower_than_the_residuals_is_widened_and_its_sigma_follows() -> None:
    naive, truth = _overconfident_odometry(noise_fit=False)
    fitted, _ = _overconfident_odometry(noise_fit=True)
    out_naive, out_fit = solve(naive), solve(fitted)
    assert out_naive.noise_scale == {}
    assert _odometry_z(out_naive, truth).max() > 3.0  # the claimed sigmas make it optimistic
    scale = np.asarray(out_fit.noise_scale["odometry"])
    assert scale[2] > 5.0, scale  # the heading, claimed 10 times too narrow
    assert out_fit.odometry.sigma["angular_scale"] > 2.0 * out_naive.odometry.sigma["angular_scale"]
    assert _odometry_z(out_fit, truth)[1] < _odometry_z(out_naive, truth)[1]
