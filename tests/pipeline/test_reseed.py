"""Measuring a LiDAR again from the solution when the wheels deskewed its turning sweeps through the
log's guess (``frontend.reseed.turning_sweep_rad``).

The end-to-end case is ``configs/sim/scenarios/jeeves_sparse_hall_tight_fig8.yaml``: a 4 Hz LiDAR
whose own odometry disagrees with the wheels on most sweeps in the sparse hall, driving a
figure-eight of 0.6 m radius (about 11 degrees per sweep), from a guess 41 mm / 2.7 degrees off.
Measured once, every sensor's yaw came out 0.6 degree off at 6-8 sigma.
"""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calibtool.config import config_from_dict
from calibtool.geometry import T_from_vec6
from calibtool.pipeline.compare import compare
from calibtool.pipeline.simulate import simulate_scenario
from calibtool.pipeline.solve import far_from_guess, guess_deskew_turn_rad, solve_logs
from calibtool.report import write_run_dir

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "sim" / "scenarios" / "jeeves_sparse_hall_tight_fig8.yaml"
PARAMS = ("x", "y", "z", "roll", "pitch", "yaw")


def _logs(turns_rad: list[list[float]], keyframes: list[int], guess: np.ndarray):  # type: ignore[no-untyped-def]
    """One LogMeasurements stand-in per log with a sensor 'lidar' whose keyframe sweeps the wheels
    deskewed through ``guess`` turned ``turns_rad``."""
    return [
        SimpleNamespace(
            sensors={
                "lidar": SimpleNamespace(
                    setup=SimpleNamespace(T_base_sensor_init=guess),
                    guess=None,
                    guess_deskew_turns_rad=np.asarray(t, float),
                    keyframe_stamps_ns=np.arange(n, dtype=np.int64),
                )
            }
        )
        for t, n in zip(turns_rad, keyframes, strict=True)
    ]


def _solved(T: np.ndarray, verdict: str = "observable"):  # type: ignore[no-untyped-def]
    return SimpleNamespace(
        sensors={"lidar": SimpleNamespace(T_base_sensor=T, observability=dict.fromkeys(PARAMS, verdict))}
    )


def test_the_turn_through_the_guess_is_averaged_over_every_keyframe_of_every_log():
    guess = np.eye(4)
    logs = _logs([[0.2, 0.1], [0.3]], [10, 20], guess)
    assert guess_deskew_turn_rad(logs, "lidar") == pytest.approx(0.6 / 30)
    assert guess_deskew_turn_rad(_logs([[]], [5], guess), "lidar") == 0.0


def test_a_lidar_whose_turning_sweeps_went_through_the_guess_is_held_to_the_tighter_limits():
    cfg = config_from_dict({})
    lim = cfg.frontend.reseed
    guess = T_from_vec6(np.array([0.05, 0.0, 1.15, 0.0, 0.0, 0.0]))
    solved = T_from_vec6(np.array([0.05, 0.02, 1.15, 0.03, 0.0, 0.0]))  # 20 mm, 1.7 deg: within 0.1 m / 5 deg
    turning = [[0.2] * 9]  # 9 of 10 keyframes turned 0.2 rad through the guess: 0.18 rad on average
    assert 0.18 > lim.turning_sweep_rad
    far = far_from_guess(_logs(turning, [10], guess), _solved(solved), cfg)
    assert set(far) == {"lidar"} and np.array_equal(far["lidar"], solved)
    # a drive whose sweeps through the guess hardly turned keeps the usual limits
    straight = [[0.001] * 9]
    assert far_from_guess(_logs(straight, [10], guess), _solved(solved), cfg) == {}
    # so does a solution within the tighter limits, and one the data leave undetermined
    close = T_from_vec6(np.array([0.052, 0.0, 1.15, 0.001, 0.0, 0.0]))
    assert far_from_guess(_logs(turning, [10], guess), _solved(close), cfg) == {}
    assert far_from_guess(_logs(turning, [10], guess), _solved(solved, "weak"), cfg) == {}
    # the limits are the config's
    loose = config_from_dict({"frontend": {"reseed": {"turning_sweep_rad": 0.5}}})
    assert far_from_guess(_logs(turning, [10], guess), _solved(solved), loose) == {}


def _solved_with(T: np.ndarray, verdicts: dict[str, str]):  # type: ignore[no-untyped-def]
    obs = {**dict.fromkeys(PARAMS, "observable"), **verdicts}
    return SimpleNamespace(sensors={"lidar": SimpleNamespace(T_base_sensor=T, observability=obs)})


def test_a_determined_pose_is_measured_again_whatever_its_clock_offset_or_held_parameters():
    """Only the pose's own verdicts keep it from being measured again: a clock offset still `weak`
    or held by the config, or a pose parameter the sensor type cannot see (a 2D laser's z, roll,
    pitch: `not_estimated`), left a LiDAR's yaw with its guess's error after a figure-eight."""
    cfg = config_from_dict({})
    guess = T_from_vec6(np.array([0.05, 0.0, 1.15, 0.0, 0.0, 0.0]))
    solved = T_from_vec6(np.array([0.05, 0.02, 1.15, 0.03, 0.0, 0.0]))
    turning = _logs([[0.2] * 9], [10], guess)
    for verdicts in (
        {"time_offset_s": "weak"},
        {"time_offset_s": "not_estimated"},
        {"time_offset_s": "unobservable"},
        {"z": "not_estimated", "roll": "not_estimated", "pitch": "not_estimated"},
    ):
        far = far_from_guess(turning, _solved_with(solved, verdicts), cfg)
        assert set(far) == {"lidar"}, verdicts
    # a pose parameter the data leave weak or undetermined still keeps the pose from it
    for verdicts in ({"y": "weak"}, {"yaw": "unobservable", "time_offset_s": "observable"}):
        assert far_from_guess(turning, _solved_with(solved, verdicts), cfg) == {}, verdicts


@pytest.fixture(scope="module")
def tight_fig8(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tight_fig8")
    log = tmp / SCENARIO.stem
    simulate_scenario(SCENARIO, log)
    result = solve_logs([log], config_from_dict({}))
    out = tmp / "run"
    write_run_dir(result, out)
    return log, result, out


def test_a_tight_figure_eight_in_the_sparse_hall_measures_the_lidar_again_and_every_yaw_is_within_3_sigma(
    tight_fig8,
):
    log, result, out = tight_fig8
    assert any("re05: solved" in n and "measured again from the solution" in n for n in result.notes), (
        result.notes
    )
    cmp = compare(out, f"{log}.truth.yaml")
    assert cmp.summary()["all_within_3sigma"] is True, cmp.pretty_str()
    for p in cmp.to_dict()["parameters"]:
        if p["parameter"].endswith(".yaw"):
            assert abs(np.degrees(p["error"])) < 0.15, p
