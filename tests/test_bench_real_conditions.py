"""bench_real_conditions.py's scenarios: the harder conditions change what they say and nothing else."""

from __future__ import annotations

import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import bench_real_conditions as brc  # noqa: E402

from calibtool.sim.loading import load_robot, load_scenario, load_world  # noqa: E402


def test_the_default_draw_is_unchanged_by_an_empty_harder() -> None:
    assert brc.scenario(3, False) == brc.scenario(3, False, brc.Harder())
    assert brc.scenario(3, False)["name"] == "fig8_real_3"


def test_harder_conditions_set_offsets_height_slips_and_crowd_and_name_the_log() -> None:
    base = brc.scenario(2, False)
    harder = brc.Harder(offset_ms=(100.0, 200.0), height_m=0.45, slips=(5, 0.4), crowd=5)
    spec = brc.scenario(2, False, harder)
    assert spec["name"] == "fig8_real_2_off100-200ms_h0.45m_slip5x0.4_crowd5"
    offsets = [1e3 * s["stamp_error_s"] for s in spec["robot_overrides"]["sensors"].values()]
    assert all(100.0 <= abs(o) <= 200.0 for o in offsets)
    assert spec["robot_overrides"]["base_link_height_m"] == 0.45
    assert spec["robot_overrides"]["footprint_frame"] == "base_footprint"
    assert spec["robot_overrides"]["drive"]["slip"] == {"count": 5, "duration_s": 0.6, "max_frac": 0.4}
    assert spec["world_overrides"]["crowd"]["count"] == 5
    # everything else as in the default draw (drops, the LiDAR's time field, the world)
    for name, s in spec["robot_overrides"]["sensors"].items():
        rest = {k: v for k, v in s.items() if k != "stamp_error_s"}
        assert rest == {
            k: v for k, v in base["robot_overrides"]["sensors"][name].items() if k != "stamp_error_s"
        }
    assert spec["world"] == base["world"] and spec["motion"] == base["motion"]


def test_a_harder_scenario_is_a_valid_simulator_spec() -> None:
    spec = brc.scenario(1, False, brc.Harder(offset_ms=(100.0, 200.0), slips=(5, 0.4), crowd=5))
    scenario, base_dir = load_scenario(spec)
    robot = load_robot(scenario.robot, scenario.robot_overrides, base_dir)
    world = load_world(scenario.world, base_dir, scenario.world_overrides)
    assert robot.drive.slip is not None and robot.drive.slip.count == 5
    assert world.crowd is not None and world.crowd.count == 5
