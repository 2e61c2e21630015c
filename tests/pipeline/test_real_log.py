"""The shared real robot's log (a Hokuyo URG and wheel odometry, 86 s): what `solve` gets from it.

The robot's odometry reports short turn commands (0.05 s pulses of 1.57 rad/s on /cmd_vel) that the
drive does not follow: between consecutive scans matched to each other it turned 0.65-0.69 times
what the wheels reported while driving (every turn there is such a pulse), and 0.97-1.00 times in
its spins in place, with the scans' stamps 0.14-0.16 s behind the odometry's clock
(`bench/bench_real_log.py`'s model-free check, whole log and halves). A constant wheel scale
fitted across both put the angular scale at 0.71-0.74 and the clock offset at -70 ms; the
odometry's heading sigma now covers such transients and no keyframe sits on one.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from calibtool.config import config_from_dict
from calibtool.frontend.motion import turn_rate_excess
from calibtool.io import open_log
from calibtool.pipeline.discover import discover
from calibtool.pipeline.measure import load_wheel_odometry
from calibtool.pipeline.solve import solve_logs
from calibtool.report import write_run_dir

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / ".." / "shared" / "data" / "bags" / "zaki0929__bagfiles__2019-jan17-expt08.bag"


@pytest.fixture(scope="module")
def real() -> Path:
    if not REAL.is_file():
        pytest.skip(f"shared real log not found at {REAL}")
    return REAL


def test_the_odometry_s_turn_pulses_are_found(real: Path) -> None:
    cfg = config_from_dict({})
    with open_log(real) as log:
        odom = load_wheel_odometry(log, discover(log, cfg, include_laser2d=True), cfg)
    t = odom.stamps_ns[0] + np.arange(0, 85, 0.5) * 1e9
    excess = turn_rate_excess(t[:-1].astype(np.int64), t[1:].astype(np.int64), odom.heading_at, 0.1)
    pulses = int((excess > 0.5).sum())  # frontend.keyframes.max_turn_rate_excess_radps
    # /cmd_vel holds 31 turn pulses while driving; some come two in one span, some across two
    assert 15 <= pulses <= 40, pulses
    assert np.median(excess) < 0.15  # the rest of the drive is smooth


def test_the_whole_log_solves_to_the_offset_and_turn_the_scans_show(real: Path, tmp_path: Path) -> None:
    result = solve_logs([real], config_from_dict({}))
    laser = result.sensors["laser"]
    scales = result.odometry.params
    # the model-free check gives -145 ms (whole) and -140 / -160 ms (halves); the solve -167 to -191
    assert -0.21 <= laser.time_offset_s <= -0.12, laser.time_offset_s
    assert 0.93 <= scales["angular_scale"] <= 1.07, scales
    assert result.status.value != "ok"  # the offset and the angular scale stay weak on this drive
    # the scans are stamped in base_link itself: the outputs give the laser a frame of its own
    write_run_dir(result, tmp_path / "run", html=False)
    joints = ET.parse(tmp_path / "run" / "sensors.urdf.xacro").getroot().findall("joint")
    assert [(j.find("parent").get("link"), j.find("child").get("link")) for j in joints] == [
        ("base_link", "laser_link")
    ]
    deployed = yaml.safe_load((tmp_path / "run" / "calibration.yaml").read_text())["sensors"]["laser"]
    assert deployed["joint"]["child"] == "laser_link"
    assert "set the driver's frame_id to laser_link" in deployed["joint"]["note"]
