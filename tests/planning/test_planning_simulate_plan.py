"""``calibtool simulate --motion PLAN.yaml --start-pose X,Y,YAW``: a plan is driven as written, from there."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from calibtool.cli import app
from calibtool.planning.candidates import rollout
from calibtool.planning.plan_file import plan_from_mapping, write_plan_file
from calibtool.planning.settings import PlanningLimits
from calibtool.sim.loading import load_robot

runner = CliRunner()
ROOM: dict[str, Any] = {
    "name": "plan_room",
    "floor": {"size_m": [8.0, 7.0]},
    "ceiling": {"height_m": 2.5},
    "enclosure": {"size_m": [6.0, 5.0], "height_m": 2.5, "thickness_m": 0.1},
}
LIGHT = {
    "sensors": {
        "re05": {"beams": 4, "azimuth_steps": 90, "rate_hz": 5.0},
        "kinect": {"resolution": [16, 12], "rate_hz": 2.0},
        "xtion": {"resolution": [16, 12], "rate_hz": 2.0},
    }
}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory, plans: Any) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("simplan")
    world = d / "world.yaml"
    world.write_text(yaml.safe_dump(ROOM))
    robot = d / "robot.yaml"
    robot.write_text(yaml.safe_dump(load_robot("jeeves", LIGHT).model_dump(mode="json")))
    plan = d / "PLAN.yaml"
    write_plan_file(plan, plan_from_mapping(plans.plan(("spin +90°", "straight +0.5 m"))))
    done = d / "DONE.yaml"
    write_plan_file(done, plan_from_mapping(plans.converged()))
    return {"world": world, "robot": robot, "plan": plan, "done": done, "dir": d}


def _simulate(files: dict[str, Path], *extra: str, motion: str = "plan") -> Any:
    args = ["simulate", "--world", str(files["world"]), "--robot", str(files["robot"])]
    return runner.invoke(app, [*args, "--motion", str(files[motion]), "-q", *extra])


def test_a_plan_file_is_driven_from_the_given_start_pose(files: dict[str, Path]):
    out = files["dir"] / "next"
    res = _simulate(files, "--start-pose", "-1.2,0.4,0.5", "--out", str(out))
    assert res.exit_code == 0, res.output
    truth = yaml.safe_load(Path(f"{out}.truth.yaml").read_text())
    odom = truth["scenario"]["odom_in_world"]
    assert odom["translation_m"][:2] == pytest.approx([-1.2, 0.4])
    assert odom["rotation_rpy_rad"][2] == pytest.approx(0.5)
    # the true trajectory (odom, from its origin) is the plan's rollout
    tum = np.loadtxt(out.parent / truth["trajectory_tum"])
    items = yaml.safe_load(files["plan"].read_text())["primitives"]
    r = rollout((0.0, 0.0), 0.0, items, PlanningLimits())
    t_rel = tum[:, 0] - tum[0, 0]
    inside = t_rel <= r.duration_s
    x = np.interp(t_rel[inside], r.t_s, r.xy_m[:, 0])
    y = np.interp(t_rel[inside], r.t_s, r.xy_m[:, 1])
    assert np.max(np.hypot(tum[inside, 1] - x, tum[inside, 2] - y)) < 1e-4
    assert tum[-1, 1] == pytest.approx(0.5 * math.cos(math.pi / 2), abs=1e-6)
    assert tum[-1, 2] == pytest.approx(0.5, abs=1e-6)


def test_a_converged_plan_and_bad_start_poses_are_one_line_errors(files: dict[str, Path]):
    res = _simulate(files, "--out", str(files["dir"] / "done"), motion="done")
    assert res.exit_code == 2 and "status converged: it drives nothing" in res.output
    assert res.output.count("\n") == 1
    for bad in ("1,2", "a,b,c", "1,2,nan"):
        res = _simulate(files, "--start-pose", bad, "--out", str(files["dir"] / "bad"))
        assert res.exit_code == 2 and "X,Y,YAW" in res.output, res.output
        assert res.output.count("\n") == 1
    res = runner.invoke(
        app, ["simulate", "--scenario", "jeeves_room_fig8", "--start-pose", "0,0,0", "--out", "x"]
    )
    assert res.exit_code == 2 and "a scenario sets its own start_pose" in res.output
    assert not (files["dir"] / "bad").exists()
