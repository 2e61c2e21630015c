"""bench/_loop.py (the closed-loop planning benchmark's helpers) and bench_planning.py's checks."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import _loop  # noqa: E402

from calibtool.sim.loading import load_motion, load_world  # noqa: E402
from calibtool.sim.specs import StartPose  # noqa: E402
from calibtool.sim.world import World  # noqa: E402

TOL = {
    "translation_m": 0.005,
    "rotation_rad": 0.002,
    "odometry_scale": 0.001,
    "odometry_curvature_radpm": 0.001,
    "odometry_geometry_m": 0.0005,
    "time_offset_s": 0.002,
}
LIMITS = _loop.limits_doc()
RADIUS = 0.45


def _result(sigma_x: float | None = 0.001, time_verdict: str = "observable") -> dict[str, object]:
    return {
        "sensors": {
            "lidar": {
                "param_names": ["x", "yaw", "time_offset_s"],
                "sigma": {"x": sigma_x, "yaw": 0.001, "time_offset_s": 0.5},
                "observable": {"x": "observable", "yaw": "observable", "time_offset_s": time_verdict},
            }
        },
        "odometry": {
            "model": "twist_scale",
            "param_names": ["linear_scale", "curvature_radpm"],
            "sigma": {"linear_scale": 0.0005, "curvature_radpm": 0.0005},
            "observable": {"linear_scale": "observable", "curvature_radpm": "observable"},
        },
        "effective_config": {"solver": {"observability": {"tolerances": TOL}}},
    }


def test_end_pose_and_compose_put_the_odom_pose_in_the_world(tmp_path: Path) -> None:
    tum = tmp_path / "a.trajectory.tum"
    q = math.sin(math.pi / 4), math.cos(math.pi / 4)  # yaw +90 deg
    tum.write_text(f"1.0 0 0 0 0 0 0 1\n2.0 1.0 0.0 0 0 0 {q[0]} {q[1]}\n", encoding="utf-8")
    x, y, yaw = _loop.end_pose_in_odom(tum)
    assert (x, y) == (1.0, 0.0)
    assert yaw == pytest.approx(math.pi / 2)
    world = _loop.compose(StartPose(xy_m=(-13.0, 2.0), yaw_rad=math.pi / 2), (x, y, yaw))
    assert world.xy_m == pytest.approx((-13.0, 3.0))
    assert world.yaw_rad == pytest.approx(math.pi)  # wrapped into (-pi, pi]
    assert _loop.path_length_m(tum) == pytest.approx(1.0)


def test_end_pose_rejects_a_file_that_is_not_tum(tmp_path: Path) -> None:
    bad = tmp_path / "b.tum"
    bad.write_text("1.0 2.0 3.0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="expected TUM rows"):
        _loop.end_pose_in_odom(bad)


def test_judge_needs_every_sigma_and_every_true_error_within_tolerance() -> None:
    res = _result()
    errors = {
        "lidar.x": 0.001,
        "lidar.yaw": -0.001,
        "lidar.time_offset_s": 0.001,
        "odometry.linear_scale": 0.0002,
        "odometry.curvature_radpm": 0.0001,
    }
    v = _loop.judge(res, errors)
    assert v.sigma_over_tol["lidar.time_offset_s"] == pytest.approx(250.0)
    assert not v.converged and v.errors_met and not v.sigmas_met
    assert v.worst("sigma") == ("lidar.time_offset_s", pytest.approx(250.0))
    # the clock offset not estimated: left out, the rest converged
    held = _loop.judge(_result(time_verdict="not_estimated"), errors)
    assert "lidar.time_offset_s" not in held.sigma_over_tol and held.converged
    # a true error beyond its tolerance blocks convergence, so does a parameter the truth lacks
    off = _loop.judge(_result(time_verdict="not_estimated"), {**errors, "lidar.x": -0.006})
    assert off.error_over_tol["lidar.x"] == pytest.approx(1.2) and not off.converged
    missing = {k: v for k, v in errors.items() if k != "lidar.yaw"}
    assert not _loop.judge(_result(time_verdict="not_estimated"), missing).converged
    # no sigma (a failed solve) is infinitely far off
    assert _loop.judge(_result(sigma_x=None), errors).sigma_over_tol["lidar.x"] == math.inf


def test_tolerances_follow_the_odometry_model() -> None:
    res = _result()
    assert _loop.tolerances(res, ["odometry.linear_scale", "lidar.yaw"]) == {
        "odometry.linear_scale": TOL["odometry_scale"],
        "lidar.yaw": TOL["rotation_rad"],
    }
    res["odometry"]["model"] = "wheel_geometry"  # type: ignore[index]
    assert _loop.tolerances(res, ["odometry.left_radius_m"])["odometry.left_radius_m"] == 0.0005
    with pytest.raises(ValueError, match="no tolerance"):
        _loop.tolerances(res, ["lidar.focal"])


def test_flat_predicted_reads_both_sigma_layouts() -> None:
    plan = {
        "predicted": {
            "sensors": {"a": {"sigma": {"x": 0.1}}, "b": {"yaw": 0.2}},
            "odometry": {"sigma": {"linear_scale": 0.3}},
        }
    }
    assert _loop.flat_predicted(plan) == {"a.x": 0.1, "b.yaw": 0.2, "odometry.linear_scale": 0.3}
    assert _loop.flat_predicted({}) == {}


def test_transformed_scales_lengths_and_mirrors_signs() -> None:
    prims = [
        {"straight": {"distance_m": 1.0}},
        {"arc": {"radius_m": 2.0, "angle_rad": 1.0}},
        {"figure_eight": {"radius_m": 0.9, "loops": 1}},
    ]
    out = _loop.transformed(prims, 0.5, mirror=True)
    assert out == [
        {"straight": {"distance_m": -0.5}},
        {"arc": {"radius_m": 1.0, "angle_rad": -1.0}},
        {"figure_eight": {"radius_m": 0.45, "loops": 1}},
    ]
    assert prims[0] == {"straight": {"distance_m": 1.0}}  # input untouched


@pytest.fixture(scope="module")
def corridor() -> World:
    return World(load_world("corridor"))


def test_the_figure_eight_is_shrunk_to_fit_the_corridor(corridor: World) -> None:
    start = load_world("corridor").start_pose
    prims = [{"figure_eight": {"radius_m": 0.9, "loops": 1}}]
    assert not _loop.fits(corridor, _loop.motion_doc("f8", prims, LIMITS), start, RADIUS)
    fitted = _loop.fit_recipe(corridor, "f8", prims, LIMITS, start, RADIUS, mirror_allowed=False)
    assert fitted is not None and fitted.scale < 1.0
    assert _loop.fits(corridor, fitted.motion, start, RADIUS)
    # 4 r across plus the footprint must fit in the 2 m corridor
    r = fitted.motion["primitives"][0]["figure_eight"]["radius_m"]
    assert 2 * r + RADIUS <= 1.0


def test_a_recipe_facing_a_wall_is_mirrored(corridor: World) -> None:
    near_east_end = StartPose(xy_m=(13.2, 0.0), yaw_rad=0.0)  # 1.8 m from the end wall
    prims = [{"straight": {"distance_m": 1.5}}]
    fitted = _loop.fit_recipe(corridor, "s", prims, LIMITS, near_east_end, RADIUS)
    assert fitted is not None and fitted.mirrored and fitted.scale == 1.0
    assert (
        _loop.fit_recipe(corridor, "s", prims, LIMITS, near_east_end, RADIUS, mirror_allowed=False)
        is not None
    )
    across = StartPose(xy_m=(14.4, 0.0), yaw_rad=math.pi / 2)  # facing a side wall 1 m away
    long = [{"straight": {"distance_m": 5.0}}]  # even a fifth of it, either way, meets a wall
    assert _loop.fit_recipe(corridor, "s", long, LIMITS, across, RADIUS) is None


def test_random_chunks_are_collision_free_long_enough_and_seeded(corridor: World) -> None:
    start = load_world("corridor").start_pose
    a, rej_a = _loop.random_chunk(np.random.default_rng(3), corridor, start, LIMITS, RADIUS, 12.0)
    b, rej_b = _loop.random_chunk(np.random.default_rng(3), corridor, start, LIMITS, RADIUS, 12.0)
    assert a == b and rej_a == rej_b
    assert a is not None and _loop.fits(corridor, a, start, RADIUS)
    assert _loop.chunk_duration_s(a) >= 12.0
    assert rej_a > 0  # arcs of 0.5-2 m do not all fit in a 2 m corridor
    load_motion(a)  # a valid motion file
    boxed = StartPose(xy_m=(14.6, 0.0), yaw_rad=0.0)  # 0.4 m from the end wall: nothing fits
    none, _ = _loop.random_chunk(np.random.default_rng(3), corridor, boxed, LIMITS, RADIUS, 12.0, attempts=5)
    assert none is None


def test_lockstep_solves_each_round_of_the_active_cells_as_one_batch() -> None:
    stops = {"a": 1, "b": 3, "c": 2}  # the cell stops when preparing this round
    calls: list[tuple[str, ...]] = []
    solved: dict[str, list[int]] = {c: [] for c in stops}

    def prepare(cell: str, k: int) -> _loop.SolveJob | None:
        calls.append(("prepare", cell, str(k)))
        if k == stops[cell]:
            return None
        assert solved[cell] == list(range(1, k))  # round k - 1 was absorbed before round k
        return _loop.SolveJob(f"{cell}_{k}", tuple(f"{cell}{i}.mcap" for i in range(k + 1)))

    def solve(k: int, solves: list[_loop.SolveJob]) -> dict[str, int]:
        calls.append(("solve", str(k), *(j.name for j in solves)))
        return {j.name: len(j.logs) for j in solves}

    def absorb(cell: str, k: int, entry: int) -> None:
        assert entry == k + 1  # the entry of this cell's own job
        solved[cell].append(k)

    rounds = _loop.lockstep(list(stops), prepare, solve, absorb, jobs=2)
    assert rounds == 2
    assert [c for c in calls if c[0] == "solve"] == [("solve", "1", "b_1", "c_1"), ("solve", "2", "b_2")]
    assert solved == {"a": [], "b": [1, 2], "c": [1]}
    # a stopped cell is not asked again; the last round asks only the cells still active
    assert [c[1] for c in calls if c[0] == "prepare"] == ["a", "b", "c", "b", "c", "b"]


def test_lockstep_refuses_two_solves_of_one_name() -> None:
    def prepare(cell: str, k: int) -> _loop.SolveJob:
        return _loop.SolveJob("same", ())

    with pytest.raises(ValueError, match="round 1: job names must be unique"):
        _loop.lockstep(["a", "b"], prepare, lambda k, s: {}, lambda c, k, e: None)


def test_a_simulation_recorded_earlier_is_reused_and_another_one_redone(tmp_path: Path) -> None:
    import bench_planning

    motion = bench_planning.MOTIONS / f"{bench_planning.FIRST_DRIVE}.yaml"
    start = load_world("corridor").start_pose
    out = tmp_path / "log_0"
    first = bench_planning.simulate_cached("corridor", motion, out, 5, start, False)
    stamps = {p: p.stat().st_mtime_ns for p in Path(first["log"]).rglob("*")}
    again = bench_planning.simulate_cached("corridor", motion, out, 5, start, False)
    # the same log untouched (a batch would skip its solve), the same record, the end pose rebuilt
    assert {p: p.stat().st_mtime_ns for p in Path(first["log"]).rglob("*")} == stamps
    assert again == first and isinstance(again["end"], StartPose)
    other = bench_planning.simulate_cached("corridor", motion, out, 6, start, False)  # another seed
    assert {p: p.stat().st_mtime_ns for p in Path(other["log"]).rglob("*")} != stamps
    assert json.loads((tmp_path / "log_0.sim.json").read_text())["key"]["seed"] == 6


def test_a_recipe_stalls_only_on_a_parameter_far_off_that_two_chunks_did_not_move() -> None:
    import bench_planning

    def steps(*chains: dict[str, float]) -> list[dict[str, object]]:
        return [{"sigma_over_tol": c} for c in chains]

    # the scale held by its prior through two spins: stalled
    flat = steps(
        {"odometry.linear_scale": 3.0}, {"odometry.linear_scale": 2.99}, {"odometry.linear_scale": 2.98}
    )
    assert bench_planning.stalled(flat) == "odometry.linear_scale"
    assert bench_planning.stalled(flat[:2]) is None  # one chunk says nothing yet
    # still falling, if slowly: not stalled
    falling = steps({"a": 3.0}, {"a": 2.8}, {"a": 2.75})
    assert bench_planning.stalled(falling) is None
    # flat but close to its tolerance: more of the same may still bring it in
    near = steps({"a": 1.4}, {"a": 1.4}, {"a": 1.4})
    assert bench_planning.stalled(near) is None
    # one flat parameter among falling ones stalls the cell
    mixed = steps({"a": 4.0, "b": 2.0}, {"a": 3.0, "b": 2.0}, {"a": 2.0, "b": 1.99})
    assert bench_planning.stalled(mixed) == "b"
    # a parameter new in the last solve is not judged
    new = steps({"a": 1.0}, {"a": 1.0}, {"a": 1.0, "c": 5.0})
    assert bench_planning.stalled(new) is None
