"""TUM trajectory files: 8 columns, exact nanosecond stamps, poses reproduced."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibtool.geometry import T_from_xyz_quat
from calibtool.report.tum import seconds_text, tum_filename
from calibtool.result import CalibrationResult, TrajectoryOut


def test_files_have_eight_columns_and_reproduce_poses(written: tuple[CalibrationResult, Path]) -> None:
    result, run = written
    for traj in result.trajectories:
        path = run / tum_filename(traj)
        rows = [ln.split() for ln in path.read_text().splitlines() if not ln.startswith("#")]
        assert len(rows) == len(traj.stamps_ns) and all(len(r) == 8 for r in rows)
        table = np.loadtxt(path, comments="#")
        assert table.shape == (len(traj.stamps_ns), 8)
        for row, stamp, T in zip(rows, traj.stamps_ns, traj.T_odom_base, strict=True):
            whole, frac = row[0].split(".")
            assert int(whole) * 1_000_000_000 + int(frac) == stamp
            values = [float(v) for v in row[1:]]
            assert np.allclose(T_from_xyz_quat(values[:3], values[3:]), T, rtol=0, atol=1e-12)


def test_names_and_stamp_text() -> None:
    traj = TrajectoryOut("log/with space", np.array([0]), np.eye(4)[None], "wheel_odometry")
    assert tum_filename(traj) == "trajectory_log_with_space_wheel_odometry.tum"
    assert seconds_text(1_000_000_002) == "1.000000002"
    assert seconds_text(5) == "0.000000005"
    assert seconds_text(-1_500_000_000) == "-1.500000000"
