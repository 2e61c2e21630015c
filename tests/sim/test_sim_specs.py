"""Scenario files: built-ins load, bad files fail with a SimulationError that names the problem."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from calibtool.errors import SimulationError
from calibtool.pipeline.simulate import simulate, simulate_scenario
from calibtool.sim.engine import prepare
from calibtool.sim.loading import (
    deep_merge,
    known_names,
    load_motion,
    load_robot,
    load_scenario,
    load_world,
)
from calibtool.sim.specs import KNOWN_PRIMITIVES


@pytest.mark.parametrize("kind", ["world", "robot", "motion", "scenario"])
def test_builtin_files_load(kind: str) -> None:
    names = known_names(kind)  # type: ignore[arg-type]
    assert names, f"no built-in {kind}s"
    loader = {"world": load_world, "robot": load_robot, "motion": load_motion, "scenario": load_scenario}[
        kind
    ]
    for name in names:
        loader(name)


def test_required_builtins_exist() -> None:
    assert {"room", "corridor", "hall"} <= set(known_names("world"))
    assert "jeeves" in known_names("robot")
    assert {"jeeves_room_fig8", "jeeves_room_straight", "jeeves_corridor"} <= set(known_names("scenario"))


@pytest.mark.parametrize("name", ["jeeves_room_fig8", "jeeves_room_straight", "jeeves_corridor"])
def test_scenarios_are_collision_free(name: str) -> None:
    spec, base = load_scenario(name)
    prepare(
        load_world(spec.world, base),
        load_robot(spec.robot, spec.robot_overrides, base),
        load_motion(spec.motion, base),
        seed=spec.seed,
        duration_s=spec.duration_s,
        start_pose=spec.start_pose,
        check_collisions=True,
    )


def test_jeeves_defaults() -> None:
    r = load_robot("jeeves")
    assert r.drive.wheel_radius_m == pytest.approx(0.2413)
    assert r.drive.track_width_m == pytest.approx(0.5382)
    assert set(r.sensors) == {"re05", "kinect", "xtion"}
    assert r.sensors["kinect"].frame_id == "kinect_depth_optical_frame"
    assert r.sensors["xtion"].frame_id == "xtion_depth_optical_frame"
    lidar = r.sensors["re05"]
    assert 10_000 <= lidar.beams * lidar.azimuth_steps <= 20_000  # type: ignore[union-attr]


def test_unknown_world_names_the_builtins(tmp_path: Path, short_motion: dict[str, Any]) -> None:
    with pytest.raises(SimulationError, match=r"unknown world 'moon'; built-in worlds: corridor, hall, room"):
        simulate("moon", "jeeves", short_motion, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_missing_world_path(tmp_path: Path) -> None:
    with pytest.raises(SimulationError, match=r"world file .*nope\.yaml not found"):
        load_world(tmp_path / "nope.yaml")


def test_negative_range_is_rejected() -> None:
    with pytest.raises(
        SimulationError, match=r"'sensors\.re05\.range_m': range_m must be \[min, max\] with 0\.0 <= min"
    ):
        load_robot("jeeves", {"sensors": {"re05": {"range_m": [-1.0, 30.0]}}})


def test_negative_noise_is_rejected() -> None:
    with pytest.raises(
        SimulationError,
        match=r"'sensors\.kinect\.depth_noise_per_m': Input should be greater than or equal to 0",
    ):
        load_robot("jeeves", {"sensors": {"kinect": {"depth_noise_per_m": -0.1}}})


def test_unknown_primitive_names_the_known_ones(limits: dict[str, float]) -> None:
    known = ", ".join(KNOWN_PRIMITIVES)
    assert known == "straight, spin, arc, figure_eight, back_and_forth, wait"
    with pytest.raises(SimulationError, match=rf"unknown primitive 'zigzag'; known primitives: {known}"):
        load_motion({"limits": limits, "primitives": [{"spin": {"angle_rad": 1.0}}, {"zigzag": {"n": 3}}]})


def test_primitive_entry_must_have_one_key(limits: dict[str, float]) -> None:
    with pytest.raises(SimulationError, match=r"primitives\[0\] must be a mapping with one key"):
        load_motion(
            {"limits": limits, "primitives": [{"spin": {"angle_rad": 1.0}, "wait": {"duration_s": 1}}]}
        )


@pytest.mark.parametrize(
    ("kind", "data", "key"),
    [
        ("robot", {"sensors": {"re05": {"rnage_m": [0.3, 30]}}}, "sensors.re05.rnage_m"),
        ("robot", {"drive": {"whel_radius_m": 0.2}}, "drive.whel_radius_m"),
        ("world", {"flor": {}}, "flor"),
        ("motion", {"primitives": [{"spin": {"angle_rad": 1.0, "speed": 2.0}}]}, "primitives.0.spin.speed"),
    ],
)
def test_unknown_key_is_named(kind: str, data: dict[str, Any], key: str, limits: dict[str, float]) -> None:
    with pytest.raises(SimulationError, match=rf"unknown key '{key}'"):
        if kind == "robot":
            load_robot("jeeves", data)
        elif kind == "world":
            load_world({"name": "w", **data})
        else:
            load_motion({"limits": limits, **data})


def test_unknown_key_in_scenario_file(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nworld: room\nrobot: jeeves\nmotion: room_fig8\nseeed: 3\n")
    with pytest.raises(SimulationError, match=r"invalid scenario .*s\.yaml: unknown key 'seeed'"):
        simulate_scenario(p, tmp_path / "out")


def test_scenario_with_unknown_motion(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nworld: room\nrobot: jeeves\nmotion: moonwalk\n")
    with pytest.raises(SimulationError, match=r"unknown motion 'moonwalk'; built-in motions: .*room_fig8"):
        simulate_scenario(p, tmp_path / "out")


def test_scenario_paths_resolve_from_its_directory(tmp_path: Path, short_motion: dict[str, Any]) -> None:
    import yaml

    (tmp_path / "m.yaml").write_text(yaml.safe_dump(short_motion))
    (tmp_path / "s.yaml").write_text("name: s\nworld: room\nrobot: jeeves\nmotion: ./m.yaml\n")
    spec, base = load_scenario(tmp_path / "s.yaml")
    assert load_motion(spec.motion, base).name == "short"


def test_unknown_object_type(small_room: dict[str, Any]) -> None:
    small_room["objects"].append({"type": "sphere", "center_m": [0, 0, 1]})
    with pytest.raises(
        SimulationError,
        match=r"'objects\.1': Input tag 'sphere' .* expected tags: 'box', 'cylinder', 'plane'",
    ):
        load_world(small_room)


def test_unknown_sensor_type() -> None:
    with pytest.raises(SimulationError, match=r"'sensors\.re05': Input tag 'radar'"):
        load_robot("jeeves", {"sensors": {"re05": {"type": "radar"}}})


def test_not_yaml_mapping(tmp_path: Path) -> None:
    p = tmp_path / "w.yaml"
    p.write_text("- just\n- a list\n")
    with pytest.raises(SimulationError, match=r"must hold a YAML mapping at top level, found list"):
        load_world(p)
    p.write_text("name: [unclosed\n")
    with pytest.raises(SimulationError, match=r"is not valid YAML"):
        load_world(p)


def test_schedule_must_respect_limits(limits: dict[str, float]) -> None:
    with pytest.raises(
        SimulationError,
        match=r"schedule rows 0->1: linear acceleration 3\.000 m/s\^2 exceeds limits\.a_max_mps2 0\.5",
    ):
        load_motion({"limits": limits, "schedule": [[0, 0, 0], [0.1, 0.3, 0]]})
    with pytest.raises(SimulationError, match=r"schedule row 1 \[1\.0, 0\.9, 0\.0\] exceeds limits"):
        load_motion({"limits": limits, "schedule": [[0, 0, 0], [1.0, 0.9, 0]]})
    with pytest.raises(SimulationError, match=r"schedule times must increase strictly"):
        load_motion({"limits": limits, "schedule": [[0, 0, 0], [1.0, 0.1, 0], [1.0, 0.1, 0]]})


def test_motion_needs_exactly_one_program(limits: dict[str, float]) -> None:
    with pytest.raises(SimulationError, match=r"exactly one of 'primitives' or 'schedule'"):
        load_motion({"limits": limits})
    with pytest.raises(SimulationError, match=r"exactly one of 'primitives' or 'schedule'"):
        load_motion(
            {
                "limits": limits,
                "primitives": [{"wait": {"duration_s": 1}}],
                "schedule": [[0, 0, 0], [1, 0, 0]],
            }
        )


def test_speed_cap_above_limit(limits: dict[str, float]) -> None:
    with pytest.raises(
        SimulationError, match=r"primitives\[0\] \(straight\): v_mps 2\.0 exceeds limits\.v_max_mps 0\.5"
    ):
        load_motion({"limits": limits, "primitives": [{"straight": {"distance_m": 1.0, "v_mps": 2.0}}]})


def test_zero_distance_rejected(limits: dict[str, float]) -> None:
    with pytest.raises(SimulationError, match=r"distance_m must be finite and non-zero"):
        load_motion({"limits": limits, "primitives": [{"straight": {"distance_m": 0.0}}]})


def test_duplicate_frame_ids_rejected() -> None:
    with pytest.raises(SimulationError, match=r"sensor frame_ids must be unique, repeated: re05_link"):
        load_robot("jeeves", {"sensors": {"kinect": {"frame_id": "re05_link"}}})


def test_overrides_merge_and_remove() -> None:
    assert deep_merge({"a": {"b": 1, "c": 2}, "d": 3}, {"a": {"b": 5}, "d": None}) == {"a": {"b": 5, "c": 2}}
    r = load_robot("jeeves", {"sensors": {"xtion": None, "re05": {"beams": 4}}})
    assert set(r.sensors) == {"re05", "kinect"}
    assert r.sensors["re05"].beams == 4  # type: ignore[union-attr]


def test_robot_files_extend_a_base() -> None:
    jeeves = load_robot("jeeves")
    with_laser = load_robot("jeeves_laser2d")
    assert with_laser.name == "jeeves_laser2d" and with_laser.description != jeeves.description
    assert with_laser.drive == jeeves.drive and set(with_laser.sensors) == {*jeeves.sensors, "laser"}
    assert with_laser.sensors["re05"] == jeeves.sensors["re05"]
    alone = load_robot("laser2d_base")
    assert set(alone.sensors) == {"laser"} and alone.drive == jeeves.drive  # null removed the 3D sensors


def test_extends_chains_and_refuses_cycles(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("extends: jeeves_laser2d\nsensors: {laser: {rate_hz: 20.0}}\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\nfootprint_radius_m: 0.5\n")
    b = load_robot(tmp_path / "b.yaml")
    assert (b.name, b.footprint_radius_m, b.sensors["laser"].rate_hz) == ("b", 0.5, 20.0)
    (tmp_path / "c.yaml").write_text("extends: d.yaml\n")
    (tmp_path / "d.yaml").write_text("extends: c.yaml\n")
    with pytest.raises(SimulationError, match=r"extends 'c\.yaml', which extends it back \(a cycle\)"):
        load_robot(tmp_path / "c.yaml")
    (tmp_path / "e.yaml").write_text("extends: [jeeves]\n")
    with pytest.raises(SimulationError, match=r"'extends' in robot file .*e\.yaml must be a robot name"):
        load_robot(tmp_path / "e.yaml")
    (tmp_path / "f.yaml").write_text("extends: no_such_robot\n")
    with pytest.raises(SimulationError, match=r"unknown robot 'no_such_robot'; built-in robots: jeeves"):
        load_robot(tmp_path / "f.yaml")


def test_bad_seed_and_format(
    tmp_path: Path, small_room: dict[str, Any], short_motion: dict[str, Any]
) -> None:
    with pytest.raises(SimulationError, match=r"seed must be a non-negative integer"):
        simulate(small_room, "jeeves", short_motion, tmp_path / "x", seed=-1)
    with pytest.raises(SimulationError, match=r"format must be one of mcap, bag, db3, got 'zip'"):
        simulate(small_room, "jeeves", short_motion, tmp_path / "x", fmt="zip")  # type: ignore[arg-type]
