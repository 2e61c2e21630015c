"""Transits to a mapped wall, a depth camera's mirrored view, and the search's trigger for them;
end to end in the hall, where the depth cameras see only the floor from the start."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calibtool.planning import transit
from calibtool.planning.belief import N_AZIMUTH_BINS, N_ELEVATION_BINS, direction_bins, mirrored_fov
from calibtool.planning.search import Node, stuck

ROOT = Path(__file__).resolve().parents[2]
REDUCED = {  # bench_real_conditions.py's reduced sensors
    "re05": {"rate_hz": 4.0, "azimuth_steps": 200, "quantum_m": 0.001953125},
    "kinect": {"rate_hz": 5.0, "resolution": [40, 30]},
    "xtion": {"rate_hz": 5.0, "resolution": [32, 24]},
}


def _frustum(half_h_deg: float, half_v_deg: float, optical: bool, lower_only: bool = False) -> np.ndarray:
    """Direction mask of a pinhole view (optical: z forward, y down; else x forward, z up)."""
    u, v = np.meshgrid(
        np.linspace(-1, 1, 60) * math.tan(math.radians(half_h_deg)),
        np.linspace(-1, 1, 40) * math.tan(math.radians(half_v_deg)),
    )
    u, v = u.ravel(), v.ravel()
    down = v > 0.0 if optical else v < 0.0
    if lower_only:
        u, v = u[down], v[down]
    P = np.column_stack([u, v, np.ones_like(u)]) if optical else np.column_stack([np.ones_like(u), -u, v])
    mask = np.zeros((N_ELEVATION_BINS, N_AZIMUTH_BINS), bool)
    e, a = direction_bins(P)
    mask[e, a] = True
    return mask


@pytest.mark.parametrize("optical", [True, False])
def test_a_camera_that_saw_only_the_floor_gets_its_whole_view_back(optical: bool) -> None:
    full = _frustum(35, 30, optical)
    lower = _frustum(35, 30, optical, lower_only=True)
    assert lower.sum() < 0.7 * full.sum()
    mirrored = mirrored_fov(lower)
    assert (mirrored & full).sum() >= 0.95 * full.sum()
    assert (mirrored & ~full).sum() <= 0.1 * full.sum()  # nothing far outside the view
    # a view seen whole is left as it is but for a border of bins its edge cuts
    assert (mirrored_fov(full) & ~full).sum() <= 0.1 * full.sum()


def test_transit_turns_the_short_way_and_drives_forwards_to_a_goal_behind() -> None:
    ahead = transit.transit_items(np.zeros(2), 0.0, np.array([4.0, 0.0]))
    assert ahead == [{"straight": {"distance_m": 4.0}}]
    left = transit.transit_items(np.zeros(2), 0.0, np.array([0.0, 3.0]))
    assert left[0]["spin"]["angle_rad"] == pytest.approx(math.pi / 2)
    assert left[1]["straight"]["distance_m"] == pytest.approx(3.0)
    behind = transit.transit_items(np.zeros(2), 0.0, np.array([-5.0, 0.5]))
    assert behind[0]["spin"]["angle_rad"] == pytest.approx(math.atan2(0.5, -5.0))
    assert behind[1]["straight"]["distance_m"] == pytest.approx(math.hypot(5.0, 0.5))
    right_behind = transit.transit_items(np.zeros(2), 0.5, np.array([-5.0, -0.5]))
    assert right_behind[0]["spin"]["angle_rad"] == pytest.approx(
        math.remainder(math.atan2(-0.5, -5.0) - 0.5, math.tau)
    )
    assert right_behind[1]["straight"]["distance_m"] > 0


def _belief(ranges_hi: list[float]) -> SimpleNamespace:
    """A hall's belief in miniature: the floor, a wall at y = 10 m and one 1 m from the start."""
    wall = np.column_stack([np.linspace(-3, 3, 50), np.full(50, 10.0), np.linspace(0, 2, 50)])
    near = np.column_stack([np.full(30, 1.0), np.linspace(-1, 1, 30), np.linspace(0, 2, 30)])
    floor = np.column_stack([np.linspace(-2, 2, 20), np.linspace(-2, 2, 20), np.zeros(20)])
    log = SimpleNamespace(
        landmark_ids=np.array([0, 1, 2]),
        landmark_coeffs=np.array([[0, 0, 1, 0.0], [0, -1, 0, 10.0], [-1, 0, 0, 1.0]]),
        landmark_is_floor=np.array([True, False, False]),
        extent_xyz=np.vstack([floor, wall, near]).astype(np.float32),
        extent_landmark=np.r_[np.zeros(20, int), np.ones(50, int), np.full(30, 2)],
        path_xy_m=np.array([[0.0, 0.0], [0.5, 0.0]]),
    )
    sensors = [SimpleNamespace(range_m=(0.5, hi)) for hi in ranges_hi]
    return SimpleNamespace(sensors=sensors, logs=[log])


def test_goals_stand_before_the_far_wall_on_the_mapped_side() -> None:
    b = _belief([18.0, 4.5, 3.6])
    goals = transit.goals(b, np.zeros(2), 6)  # type: ignore[arg-type]
    assert [g.landmark for g in goals] == [1]  # the near one is left to the primitives, the floor too
    standoff = transit.standoff_m(b)  # type: ignore[arg-type]
    assert standoff == pytest.approx(0.55 * 3.6)
    np.testing.assert_allclose(goals[0].xy_m, [0.0, 10.0 - standoff], atol=1e-6)
    assert transit.goals(_belief([18.0, 30.0]), np.zeros(2), 6) == []  # type: ignore[arg-type]
    assert transit.goals(b, np.zeros(2), 0) == []  # type: ignore[arg-type]


def test_transits_are_searched_only_when_the_first_primitives_leave_a_parameter_stuck() -> None:
    tol, est = np.ones(2), np.array([True, True])
    root = Node(None, 0.0, np.array([50.0, 2.0]))  # type: ignore[arg-type]
    moved = [Node(None, 0.0, np.array([10.0, 1.5]))]  # type: ignore[arg-type]
    still = [Node(None, 0.0, np.array([49.9, 1.0]))]  # type: ignore[arg-type]
    assert not stuck(root, moved, tol, est)
    assert stuck(root, still, tol, est)
    # beyond its tolerance but below STUCK_RATIO: the primitives are left to it
    assert not stuck(Node(None, 0.0, np.array([2.5, 2.0])), still, tol, est)  # type: ignore[arg-type]


def test_in_the_hall_plan_next_drives_to_a_wall_and_the_cameras_are_determined(tmp_path: Path) -> None:
    """The depth cameras see only the floor from the hall's start: after a figure-eight there,
    which determines the rest, no primitive moves their lever arms or yaw. plan-next drives to a
    wall; solved with that drive, the Kinect's yaw sigma falls by 10x and more, to what was predicted
    (the map holds the far wall as the LiDAR's rings from the middle of the hall; the camera sees the
    wall between them, as the belief's gap-filled extents say)."""
    import json
    import sys

    sys.path.insert(0, str(ROOT / "bench"))
    import _loop

    from calibtool.config import config_from_dict
    from calibtool.pipeline.plan import plan_next
    from calibtool.pipeline.simulate import simulate
    from calibtool.pipeline.solve import solve_logs
    from calibtool.planning.plan_file import write_plan_file
    from calibtool.report import write_run_dir
    from calibtool.sim.loading import load_world

    motion = ROOT / "configs" / "sim" / "motions" / "chunk_figure_eight.yaml"
    first = tmp_path / "log_0"
    simulate("hall", "jeeves", motion, first, seed=3, robot_overrides={"sensors": REDUCED})
    run = tmp_path / "run0"
    write_run_dir(solve_logs([first], config_from_dict({})), run, html=False)
    outcome = plan_next(run)
    assert outcome.plan.status == "plan"
    assert outcome.plan.steps[0].primitive.startswith("transit"), [s.primitive for s in outcome.plan.steps]
    before = outcome.plan.current.labels()["kinect.yaw"]
    predicted = outcome.plan.predicted.labels()["kinect.yaw"]
    assert predicted < 0.1 * before
    plan = tmp_path / "plan.yaml"
    write_plan_file(plan, outcome.plan)
    start = _loop.compose(
        load_world("hall").start_pose, _loop.end_pose_in_odom(Path(f"{first}.trajectory.tum"))
    )
    second = tmp_path / "log_1"
    simulate("hall", "jeeves", plan, second, seed=4, start_pose=start, robot_overrides={"sensors": REDUCED})
    run1 = tmp_path / "run1"
    write_run_dir(solve_logs([first, second], config_from_dict({})), run1, html=False)
    realized = json.loads((run1 / "result.json").read_text())["sensors"]["kinect"]["sigma"]["yaw"]
    assert realized < 0.1 * before
    # within the benchmark's band for one parameter of one drive (the target holds for 90 % of
    # all): the forward transit's turn towards the goal gave this solve a little more than predicted
    assert 0.7 < predicted / realized < 1.5, (predicted, realized)
