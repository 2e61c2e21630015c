"""Walking people: their motion, the analytic ray-cylinder hits, and what the sensors see of them."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from calibtool.errors import SimulationError
from calibtool.geometry import transform_points
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world
from calibtool.sim.people import People, generate_crowd, person_xy, time_on_footprint_s
from calibtool.sim.specs import CrowdSpec, PersonSpec

S = 1_000_000_000


def _person(**kw: Any) -> PersonSpec:
    base: dict[str, Any] = {"start_xy_m": (0.0, 0.0), "end_xy_m": (2.0, 0.0), "speed_mps": 1.0}
    return PersonSpec.model_validate({**base, **kw})


def test_person_walks_back_and_forth_with_pauses() -> None:
    p = _person(start_s=1.0, pause_s=0.5)  # leg 2 s, cycle 5 s
    t = np.array([0.0, 1.0, 2.0, 3.0, 3.25, 3.5, 4.5, 5.5, 5.75, 6.0, 7.0]) * S
    xy = person_xy(p, t.astype(np.int64))
    assert np.allclose(xy[:, 0], [0, 0, 1, 2, 2, 2, 1, 0, 0, 0, 1], atol=1e-9)
    assert np.allclose(xy[:, 1], 0.0)


def test_ray_cylinder_hits() -> None:
    people = People((_person(start_xy_m=(3.0, 0.0), end_xy_m=(3.0, 5.0), radius_m=0.25, height_m=1.75),))
    o = np.array(
        [
            [0.0, 0.0, 1.0],  # straight at the person: side hit at 2.75, normal incidence
            [0.0, 0.0, 2.0],  # above the head, horizontal: miss
            [3.1, 0.0, 3.0],  # from above, straight down: top disc at 1.25
            [3.0, 0.1, 1.0],  # inside the person: not seen
            [0.0, 0.0, 1.0],  # away from the person: miss
            [0.0, 0.0, 1.0],  # a direction of length 2: range in its units
        ]
    )
    d = np.array([[1, 0, 0], [1, 0, 0], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [2, 0, 0]], dtype=float)
    hits = people.intersect(o, d, 0)
    assert hits.range_m[0] == pytest.approx(2.75)
    assert hits.cos_incidence[0] == pytest.approx(1.0)
    assert hits.range_m[2] == pytest.approx(1.25) and hits.cos_incidence[2] == pytest.approx(1.0)
    assert np.isinf(hits.range_m[[1, 3, 4]]).all() and np.all(hits.reflectivity[[1, 3, 4]] == 0)
    assert hits.range_m[5] == pytest.approx(1.375)
    # an oblique hit: 45 degrees on the cylinder's side
    off = 0.25 * np.sin(np.pi / 4)
    h = people.intersect(np.array([[0.0, off, 1.0]]), np.array([[1.0, 0.0, 0.0]]), 0)
    assert h.cos_incidence[0] == pytest.approx(np.cos(np.pi / 4))
    # the person moves: at t = 2 s it is 2 m further along y, out of the ray
    assert np.isinf(people.intersect(o[:1], d[:1], 2 * S).range_m[0])


def _standing_setup(world: Any, people: list[dict[str, Any]], seed: int = 3) -> Any:
    w = load_world({**world, "people": people})
    robot = load_robot(
        "jeeves",
        {
            "sensors": {
                "re05": {"beams": 16, "azimuth_steps": 720, "dropout": 0.0, "range_noise_m": 0.002},
                "xtion": None,
            }
        },
    )
    lim = {"v_max_mps": 0.5, "w_max_radps": 1.0, "a_max_mps2": 0.5, "alpha_max_radps2": 1.5}
    motion = load_motion({"limits": lim, "primitives": [{"wait": {"duration_s": 4.0}}]})
    return prepare(w, robot, motion, seed=seed)


def _cloud_in_world(setup: Any, name: str, stamp_ns: int) -> tuple[Any, np.ndarray, np.ndarray]:
    sim = setup.sensors[name]
    frame = sim.measure(stamp_ns, setup.world, setup.world_poses)
    ok = np.isfinite(frame.points_xyz[:, 0])
    T_world_sensor = setup.T_world_odom @ setup.extrinsics[name].T_base_frame_true  # standing at the start
    return frame, transform_points(T_world_sensor, frame.points_xyz[ok].astype(np.float64)), ok


def test_lidar_sees_the_person_where_it_is_at_each_ray_time(small_room: dict[str, Any]) -> None:
    # walks across in front of the robot (+x) during the sweep, fast so that the sweep time matters
    walker = {"start_xy_m": [1.5, -2.0], "end_xy_m": [1.5, 2.0], "speed_mps": 2.0, "reflectivity": 0.8}
    setup = _standing_setup(small_room, [walker])
    person = setup.world.people.persons[0]
    stamp = S // 2
    frame, pts, ok = _cloud_in_world(setup, "re05", stamp)
    t_pts = stamp + frame.t_offsets_ns[ok].astype(np.int64)
    gap_now = np.linalg.norm(pts[:, :2] - person_xy(person, t_pts), axis=1)
    on_person = (np.abs(gap_now - person.radius_m) < 0.02) & (pts[:, 2] < person.height_m)
    assert on_person.sum() > 20
    # at the sweep start (not each ray's time) the same points are far from the cylinder's surface
    gap_start = np.linalg.norm(pts[on_person, :2] - person_xy(person, stamp), axis=1)
    assert np.median(np.abs(gap_start - person.radius_m)) > 0.05
    # intensity as other surfaces: 255 * reflectivity * cos(incidence), at most 255 * 0.8
    inten = frame.intensity[ok][on_person]
    assert inten.max() <= round(255 * 0.8) and inten.max() >= 0.95 * 255 * 0.8
    # without the person the same rays reach farther (the floor or the wall behind it)
    empty = _standing_setup(small_room, [])
    _, pts0, ok0 = _cloud_in_world(empty, "re05", stamp)
    assert np.array_equal(ok, ok0)  # same seed: same dropout and noise draws
    reach = np.linalg.norm(pts0[on_person, :2], axis=1) - np.linalg.norm(pts[on_person, :2], axis=1)
    assert reach.min() > 0.2


def test_nearer_person_gives_shorter_returns(small_room: dict[str, Any]) -> None:
    # walks straight away from the robot along +x: 1.0 m at t = 0, 2.0 m at t = 1 s
    walker = {"start_xy_m": [1.0, 0.0], "end_xy_m": [2.5, 0.0], "speed_mps": 1.0}
    setup = _standing_setup(small_room, [walker])
    sim = setup.sensors["re05"]
    T_base_sensor = setup.extrinsics["re05"].T_base_frame_true
    ranges = []
    for stamp in (0, S):
        frame = sim.measure(stamp, setup.world, setup.world_poses)
        p = frame.points_xyz.astype(np.float64)
        p_base = transform_points(T_base_sensor, p)
        ahead = (np.abs(np.arctan2(p_base[:, 1], p_base[:, 0])) < 0.05) & (p_base[:, 2] < 1.7)
        ranges.append(float(np.min(p_base[ahead, 0])))
    # the person's near side, as seen from the LiDAR at x = 0.05 (columns ahead are cast first)
    assert ranges[0] == pytest.approx(1.0 - 0.25, abs=0.02)
    assert ranges[1] == pytest.approx(2.0 - 0.25, abs=0.02)


def test_depth_camera_sees_the_person_at_the_frame_time(small_room: dict[str, Any]) -> None:
    walker = {"start_xy_m": [1.6, -1.0], "end_xy_m": [1.6, 1.0], "speed_mps": 0.5}
    setup = _standing_setup(small_room, [walker])
    person = setup.world.people.persons[0]
    stamp = 2 * S  # at the segment's middle (y = 0), in front of the camera
    _, pts, _ = _cloud_in_world(setup, "kinect", stamp)
    gap = np.linalg.norm(pts[:, :2] - person_xy(person, stamp), axis=1)
    on_person = (np.abs(gap - person.radius_m) < 0.03) & (pts[:, 2] > 0.05)  # not the floor around it
    assert on_person.sum() > 50
    _, pts0, _ = _cloud_in_world(_standing_setup(small_room, []), "kinect", stamp)
    gap0 = np.linalg.norm(pts0[:, :2] - [1.6, 0.0], axis=1)
    assert np.sum((np.abs(gap0 - 0.25) < 0.03) & (pts0[:, 2] > 0.05)) == 0
    # one second later the person has moved 0.5 m: the cloud of that time sees it there
    _, pts1, _ = _cloud_in_world(setup, "kinect", stamp + S)
    gap1 = np.linalg.norm(pts1[:, :2] - person_xy(person, stamp + S), axis=1)
    assert np.sum((np.abs(gap1 - person.radius_m) < 0.03) & (pts1[:, 2] > 0.05)) > 50
    assert person_xy(person, stamp + S)[0, 1] == pytest.approx(0.5)


def test_people_are_not_obstacles(small_room: dict[str, Any], short_motion: dict[str, Any]) -> None:
    # a person standing on the robot's start: the collision check still passes; rays from inside ignore it
    setup = prepare(
        load_world({**small_room, "people": [{"start_xy_m": [0.0, 0.0], "end_xy_m": [0.1, 0.0]}]}),
        load_robot("jeeves", {"sensors": {"kinect": None, "xtion": None}}),
        load_motion(short_motion),
        seed=1,
    )
    rec = setup.faults.people[0]
    assert rec["time_on_footprint_s"] > 1.0


def test_crowd_is_kept_off_the_robot_path(small_room: dict[str, Any], short_motion: dict[str, Any]) -> None:
    crowd = {"count": 6, "seed": 4, "area": {"min_xy_m": [-2.5, -2.0], "max_xy_m": [2.5, 2.0]}}
    setup = prepare(
        load_world({**small_room, "crowd": crowd}),
        load_robot("jeeves", {"sensors": {"kinect": None, "xtion": None}}),
        load_motion(short_motion),
        seed=1,
    )
    persons = setup.world.people.persons
    assert len(persons) == 6 and len({p.start_xy_m for p in persons}) == 6
    assert [r["time_on_footprint_s"] for r in setup.faults.people] == [0.0] * 6
    # the same draws without the robot's path put someone on the footprint
    t = np.arange(0, setup.duration_ns + 1, 50_000_000, dtype=np.int64)
    xy = setup.world_poses(t)[1][:, :2]
    from calibtool.sim.engine import stream_rng

    blind = generate_crowd(CrowdSpec.model_validate(crowd), stream_rng(4, "crowd"))
    assert max(time_on_footprint_s(p, xy, t, 0.4) for p in blind) > 0


def test_person_and_crowd_specs_are_checked(small_room: dict[str, Any]) -> None:
    with pytest.raises(SimulationError, match="start_xy_m and end_xy_m must differ"):
        load_world({**small_room, "people": [{"start_xy_m": [1, 1], "end_xy_m": [1, 1]}]})
    with pytest.raises(SimulationError, match=r"unknown key 'people\.0\.sped_mps'"):
        load_world({**small_room, "people": [{"start_xy_m": [0, 0], "end_xy_m": [1, 1], "sped_mps": 1}]})
    with pytest.raises(SimulationError, match="must be below max_xy_m"):
        load_world({**small_room, "crowd": {"count": 2, "area": {"min_xy_m": [1, 0], "max_xy_m": [0, 1]}}})
    tiny = CrowdSpec.model_validate({"count": 1, "area": {"min_xy_m": [0, 0], "max_xy_m": [0.5, 0.5]}})
    with pytest.raises(SimulationError, match="too small for segments"):
        generate_crowd(tiny, np.random.default_rng(0))


def test_dumps_leave_out_people_only_when_there_are_none(small_room: dict[str, Any]) -> None:
    assert "people" not in load_world(small_room).model_dump()
    w = load_world({**small_room, "people": [{"start_xy_m": [0, 0], "end_xy_m": [1, 1]}]})
    dumped = w.model_dump(mode="json")
    assert dumped["people"][0]["end_xy_m"] == [1.0, 1.0] and "crowd" not in dumped
    assert load_world(dumped) == w
