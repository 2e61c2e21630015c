"""Solve under the conditions of real robots: sensor clocks offset from the odometry's, base_link
above the floor with the odometry given for base_footprint (REP-120).

The log is simulated here from ``configs/sim/scenarios/jeeves_room_fig8_rep120.yaml``: header
stamps late by +35 (LiDAR), -50 and +20 ms (depth cameras), base_link 0.12 m up.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from verdicts import ODOMETRY_SCALES, assert_only_weak

from calibtool.config import config_from_dict
from calibtool.geometry import pose_error
from calibtool.pipeline.compare import compare
from calibtool.pipeline.simulate import simulate_scenario
from calibtool.pipeline.solve import solve_logs
from calibtool.report import write_run_dir
from calibtool.result import load_calibration, load_result

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "sim" / "scenarios" / "jeeves_room_fig8_rep120.yaml"


def _simulate_and_solve(tmp: Path, scenario: Path):
    """(log, result, run directory) of a zero-config solve of a log simulated from ``scenario``."""
    log = tmp / scenario.stem
    simulate_scenario(scenario, log)
    out = tmp / "run"
    result = solve_logs([log], config_from_dict({}))
    write_run_dir(result, out)
    return log, result, out


@pytest.fixture(scope="module")
def rep120_run(tmp_path_factory):
    return _simulate_and_solve(tmp_path_factory.mktemp("rep120"), SCENARIO)


def test_clock_offsets_are_recovered_within_3_ms_and_3_sigma(rep120_run):
    log, result, out = rep120_run
    truth = load_calibration(f"{log}.truth.yaml")
    for name, s in result.sensors.items():
        true_offset = truth.sensors[name].time_offset_s
        assert true_offset is not None and abs(true_offset) >= 0.02
        err = s.time_offset_s - true_offset
        sigma = s.sigma["time_offset_s"]
        assert abs(err) < 0.003 and abs(err) <= 3 * sigma, (name, err, sigma)
        assert s.observable["time_offset_s"].value == "observable"
    cmp = compare(out, f"{log}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()
    assert {p.label for p in cmp.params} >= {f"{n}.time_offset_s" for n in result.sensors}


def test_extrinsics_are_measured_from_base_link_above_the_floor(rep120_run):
    log, result, _ = rep120_run
    truth = load_calibration(f"{log}.truth.yaml")
    assert result.floor is not None and result.floor.source == "tf"
    assert result.floor.z_base_m == pytest.approx(-0.12)
    for name, s in result.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        lim_t = 0.005 if s.type.value == "lidar" else 0.01
        assert dt < lim_t and dr < np.radians(0.2), (name, dt, np.degrees(dr))
        assert abs(s.translation_m[2] - truth.sensors[name].T_base_sensor[2, 3]) < 0.004, name


def test_result_json_carries_offsets_floor_data_sigma_and_rejections(rep120_run):
    _, result, out = rep120_run
    doc = json.loads((out / "result.json").read_text())
    for name, s in doc["sensors"].items():
        assert s["param_names"][-1] == "time_offset_s" and len(s["covariance"]) == 7
        assert s["time_offset_s"] == pytest.approx(result.sensors[name].time_offset_s)
        assert s["initial"]["time_offset_s"] == 0.0
    assert doc["floor"]["source"] == "tf" and "0.120 m above" in doc["floor"]["statement"]
    assert set(doc["data_sigma"]) >= {f"{n}.time_offset_s" for n in doc["sensors"]}
    for name in doc["sensors"]:
        r = doc["rejections"][name]
        assert set(r) >= {"clouds_outside_odometry", "motions_gated_against_wheels", "planes_downweighted"}
    assert set(doc["rejections"]["odometry"]) == {"intervals_downweighted"}
    assert load_result(out).sensors.keys() == result.sensors.keys()
    calib = (out / "calibration.yaml").read_text()
    assert calib.count("time_offset_s") == len(result.sensors)


CROWD = ROOT / "configs" / "sim" / "scenarios" / "jeeves_room_fig8_crowd.yaml"


@pytest.fixture(scope="module")
def crowd_run(tmp_path_factory):
    """People walking through, three wheel-slip bursts, lost messages, a LiDAR without point times."""
    return _simulate_and_solve(tmp_path_factory.mktemp("crowd"), CROWD)


def test_people_slips_and_lost_messages_leave_every_parameter_within_3_sigma(crowd_run):
    log, result, out = crowd_run
    assert_only_weak(result, ODOMETRY_SCALES)
    truth = load_calibration(f"{log}.truth.yaml")
    for name, s in result.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        assert dt < 0.005 and dr < np.radians(0.2), (name, dt, np.degrees(dr))
    cmp = compare(out, f"{log}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()
    eq = truth.odometry_in("twist_scale")
    assert eq is not None and result.odometry is not None
    for k in ("linear_scale", "angular_scale"):  # the slip bursts do not pull the scales
        assert abs(result.odometry.params[k] - eq.params[k]) < 0.003, k


def test_the_slips_are_set_aside_and_the_lidar_gets_times_from_its_azimuths(crowd_run):
    _, result, _ = crowd_run
    assert result.rejections["odometry"]["intervals_downweighted"] >= 3
    assert any("re05: clouds without a per-point time field" in n for n in result.notes)


def test_a_log_cut_short_by_a_power_loss_is_solved_on_what_was_recorded(tmp_path):
    """The figure-eight sample's MCAP cut at 75 %: no footer, the last chunk torn."""
    src = ROOT / "sample_logs" / "jeeves_room_fig8"
    log = tmp_path / "fig8_cut"
    log.mkdir()
    mcap = src / "jeeves_room_fig8.mcap"
    data = mcap.read_bytes()
    (log / mcap.name).write_bytes(data[: int(0.75 * len(data))])
    (log / "metadata.yaml").write_text((src / "metadata.yaml").read_text())
    result = solve_logs([log], config_from_dict({}))
    assert result.status.value in ("ok", "degenerate")
    lost = [n for n in result.notes if "cut short" in n and "solved on the rest" in n]
    assert len(lost) == 1, result.notes
    truth = load_calibration(ROOT / "sample_logs" / "jeeves_room_fig8.truth.yaml")
    for name, s in result.sensors.items():
        dt, dr = pose_error(s.T_base_sensor, truth.sensors[name].T_base_sensor)
        assert dt < 0.01 and dr < np.radians(0.3), (name, dt, np.degrees(dr))
    assert mcap.read_bytes() == data  # the input is never modified
