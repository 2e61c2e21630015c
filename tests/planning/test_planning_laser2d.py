"""plan-next for a robot with a 2D laser: its lines are predicted in its scan plane, with the
covariance the front end gives them (the tilt unmeasured), and a turn is what its lever arm needs."""

from pathlib import Path

import numpy as np
import pytest

from calibtool.config import config_from_dict
from calibtool.pipeline.plan import plan_next
from calibtool.pipeline.simulate import simulate
from calibtool.pipeline.solve import solve_logs
from calibtool.planning.belief import load_belief
from calibtool.planning.predict import MeasurementModel, visible_samples
from calibtool.report import write_run_dir


@pytest.fixture(scope="module")
def laser_straight_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("laser2d_plan")
    log = tmp / "l2d_straight"
    simulate("room", "laser2d_base", "straight", log, seed=3, duration_s=6.0)
    result = solve_logs([log], config_from_dict({}))
    assert result.status.value == "degenerate"  # a straight drive leaves the lever arm open
    out = tmp / "run"
    write_run_dir(result, out, html=False)
    return out


def test_a_2d_laser_sees_only_samples_near_its_scan_plane(laser_straight_run: Path) -> None:
    belief = load_belief(laser_straight_run)
    model = MeasurementModel.of(belief, config_from_dict({}))
    log = belief.logs[-1]
    T = log.obs_T_odom_sensor[:1]
    inc = model.incidence_rad("laser")
    vis = visible_samples(belief, model.parts, log.grid.resolution_m, "laser", T, inc)
    assert vis.any()
    z_sensor = (model.parts.xyz - T[0, :3, 3]) @ T[0, :3, :3]
    assert np.all(np.abs(z_sensor[vis[0], 2]) <= 0.1 + 1e-9)
    assert model.noise["laser"].inliers_per_sample > 0


def test_plan_next_turns_a_2d_laser_on_a_straight_log_to_find_its_lever_arm(laser_straight_run: Path) -> None:
    outcome = plan_next(laser_straight_run, horizon=1)
    plan = outcome.plan
    assert plan.status == "plan"
    now, then = plan.current.labels(), plan.predicted.labels()
    assert then["laser.x"] < 0.2 * now["laser.x"] and then["laser.y"] < 0.2 * now["laser.y"]
    assert all(then[k] <= now[k] * (1 + 1e-9) for k in now)
    assert any(("spin" in p or "arc" in p) for step in plan.primitives for p in step), plan.primitives
