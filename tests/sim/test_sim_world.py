"""Worlds: ray casting against floor, ceiling, walls, objects; collision checks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from calibtool.errors import SimulationError
from calibtool.sim.engine import prepare
from calibtool.sim.loading import load_motion, load_robot, load_world
from calibtool.sim.world import World


def _cast(world: World, origin: list[float], direction: list[float]) -> float:
    h = world.cast(np.array([origin], float), np.array([direction], float))
    return float(h.range_m[0])


def test_floor_ceiling_walls(small_room: dict[str, Any]) -> None:
    w = World(load_world(small_room))
    assert _cast(w, [0, 0, 1.0], [0, 0, -1]) == pytest.approx(1.0, abs=1e-5)
    assert _cast(w, [0, 0, 1.0], [0, 0, 1]) == pytest.approx(1.5, abs=1e-5)
    assert _cast(w, [0, 0, 1.0], [-1, 0, 0]) == pytest.approx(3.0, abs=1e-5)
    assert _cast(w, [0, 0, 1.0], [0, -1, 0]) == pytest.approx(2.5, abs=1e-5)
    # the crate (centre (2, 1.5), 0.8 m cube) from the side
    assert _cast(w, [0, 1.5, 0.4], [1, 0, 0]) == pytest.approx(1.6, abs=1e-5)


def test_plane_is_two_sided_and_cylinder(small_room: dict[str, Any]) -> None:
    small_room["objects"] = [
        {"type": "plane", "center_m": [1.0, 0.0, 1.0], "normal": [1, 0, 0], "size_m": [1.0, 1.0]},
        {
            "type": "cylinder",
            "base_center_m": [-1.5, 0.0, 0.0],
            "radius_m": 0.3,
            "height_m": 2.0,
            "segments": 64,
        },
    ]
    w = World(load_world(small_room))
    assert _cast(w, [0, 0, 1.0], [1, 0, 0]) == pytest.approx(1.0, abs=1e-5)
    assert _cast(w, [2, 0, 1.0], [-1, 0, 0]) == pytest.approx(1.0, abs=1e-5)
    assert _cast(w, [0, 0, 1.0], [-1, 0, 0]) == pytest.approx(1.2, abs=2e-3)
    assert _cast(w, [0, 0, 2.2], [-1, 0, 0]) == pytest.approx(3.0, abs=1e-5)  # above the pillar


def test_open_world_misses_and_reflectivity() -> None:
    w = World(load_world({"name": "open", "floor": {"size_m": [10, 10], "reflectivity": 0.25}}))
    h = w.cast(np.array([[0, 0, 1.0], [0, 0, 1.0]]), np.array([[1.0, 0, 0], [0, 0.6, -0.8]]))
    assert np.isinf(h.range_m[0]) and h.reflectivity[0] == 0 and h.cos_incidence[0] == 0
    assert h.range_m[1] == pytest.approx(1.25, abs=1e-5)
    assert h.reflectivity[1] == pytest.approx(0.25)
    assert h.cos_incidence[1] == pytest.approx(0.8, abs=1e-5)


def test_collision_is_refused(small_room: dict[str, Any], limits: dict[str, float]) -> None:
    motion = load_motion({"limits": limits, "primitives": [{"straight": {"distance_m": 4.0}}]})
    with pytest.raises(
        SimulationError, match=r"drives the robot into an obstacle of world 'test_room' at t = .* s"
    ):
        prepare(load_world(small_room), load_robot("jeeves"), motion, seed=0)
    # allowed when asked
    prepare(load_world(small_room), load_robot("jeeves"), motion, seed=0, check_collisions=False)


def test_builtin_worlds_dimensions() -> None:
    for name, (half_x, half_y, height) in {
        "room": (4, 3, 3),
        "corridor": (15, 1, 2.6),
        "hall": (15, 10, 6),
    }.items():
        w = World(load_world(name))
        c = np.array([[0.0, 0.0, 1.0]] * 3)
        d = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
        r = w.cast(c, d).range_m
        # nothing between the centre and the +x wall, +y wall, ceiling in the built-ins
        assert r[2] == pytest.approx(height - 1.0, abs=1e-4), name
        assert r[1] <= half_y + 1e-4, name
        assert r[0] <= half_x + 1e-4, name
