"""End-to-end solve of a simulated 2D-laser robot: x, y, yaw within tolerance and 3 sigma, z, roll,
pitch held at the guess and reported with the reason, status ok."""

import json

import numpy as np
import pytest
from verdicts import ODOMETRY_SCALES, assert_only_weak

from calibtool.config import config_from_dict
from calibtool.frontend.lines import SCAN_UNSEEN_REASON
from calibtool.geometry import vec6_from_T, wrap_angle_rad
from calibtool.pipeline.compare import compare
from calibtool.pipeline.simulate import simulate
from calibtool.pipeline.solve import solve_logs
from calibtool.report import write_run_dir
from calibtool.result import load_calibration, result_summary_text

HELD = ("z", "roll", "pitch")


@pytest.fixture(scope="module")
def laser_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("laser2d")
    log = tmp / "l2d"
    simulate(
        "room",
        "laser2d_base",
        "room_fig8",
        log,
        seed=2,
        robot_overrides={"sensors": {"laser": {"rate_hz": 4}}},
    )
    result = solve_logs([log], config_from_dict({}))
    out = tmp / "run"
    write_run_dir(result, out, html=False)
    return result, out, log


def test_zero_config_finds_the_laser_and_calibrates_x_y_yaw(laser_run):
    result, out, log = laser_run
    assert_only_weak(result, (*ODOMETRY_SCALES, "laser.time_offset_s"))
    assert list(result.sensors) == ["laser"] and result.sensors["laser"].type.value == "laser2d"
    s = result.sensors["laser"]
    truth = load_calibration(f"{log}.truth.yaml").sensors["laser"]
    err = vec6_from_T(s.T_base_sensor) - vec6_from_T(truth.T_base_sensor)
    err[3:] = wrap_angle_rad(err[3:])
    assert abs(err[0]) < 0.005 and abs(err[1]) < 0.005 and abs(err[5]) < np.radians(0.1), err
    for k, name in ((0, "x"), (1, "y"), (5, "yaw")):
        assert s.observable[name].value == "observable"
        assert abs(err[k]) <= 3 * s.sigma[name], (name, err[k], s.sigma[name])
    cmp = compare(out, f"{log}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()
    assert any("laser: z, roll, pitch not estimated (held at the guess)" in n for n in cmp.notes)


def test_z_roll_pitch_are_held_at_the_guess_with_the_reason_everywhere(laser_run):
    result, out, _ = laser_run
    s = result.sensors["laser"]
    assert {p: s.observable[p].value for p in HELD} == dict.fromkeys(HELD, "not_estimated")
    assert s.not_estimated == dict.fromkeys(HELD, SCAN_UNSEEN_REASON)
    v, v0 = s.vec6, s.initial_vec6
    assert np.allclose(v[2:5], v0[2:5], atol=1e-5)
    doc = json.loads((out / "result.json").read_text())
    assert doc["sensors"]["laser"]["not_estimated"] == dict.fromkeys(HELD, SCAN_UNSEEN_REASON)
    assert f"not_estimated ({SCAN_UNSEEN_REASON})" in result_summary_text(result)
