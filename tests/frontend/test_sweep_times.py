"""Point times from azimuths for a spinning LiDAR without a time field."""

import numpy as np
import pytest

from calibtool.frontend.sweep_times import azimuth_point_times

PERIOD_NS = 100_000_000
STAMP_NS = 1_700_000_000_000_000_000


def _sweep(direction: float, start_rad: float, beams: int = 16, columns: int = 900, organized: bool = False):
    """Points of one sweep in storage order with their true times: column after column (each
    column's beams together), or beam by beam with the columns in firing order (organized)."""
    frac = np.arange(columns) / columns
    az = start_rad + direction * 2 * np.pi * frac
    elev = np.linspace(-0.26, 0.26, beams)
    r = 4.0 + np.sin(3 * az)[:, None] + 0 * elev[None, :]  # (columns, beams) ranges
    xyz = np.stack(
        [
            r * np.cos(elev)[None] * np.cos(az)[:, None],
            r * np.cos(elev)[None] * np.sin(az)[:, None],
            r * np.sin(elev)[None],
        ],
        axis=-1,
    )
    t = np.broadcast_to(STAMP_NS + np.round(frac * PERIOD_NS).astype(np.int64)[:, None], (columns, beams))
    if organized:
        xyz, t = np.swapaxes(xyz, 0, 1), t.T
    return xyz.reshape(-1, 3).astype(np.float32), t.reshape(-1)


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("organized", [False, True])
def test_times_follow_the_turn_from_the_first_point(direction: float, organized: bool) -> None:
    P, t_true = _sweep(direction, start_rad=2.0, organized=organized)
    t = azimuth_point_times(P, STAMP_NS, PERIOD_NS)
    assert t is not None
    assert np.max(np.abs(t - t_true)) <= 1  # ns, rounding only


def test_lost_points_and_a_blocked_sector_keep_the_times() -> None:
    P, t_true = _sweep(-1.0, start_rad=-1.0)
    rng = np.random.default_rng(0)
    az = np.arctan2(P[:, 1], P[:, 0])
    keep = (rng.random(len(P)) > 0.3) & ~((az > 0.3) & (az < 0.5))  # dropouts and a mast
    t = azimuth_point_times(P[keep], STAMP_NS, PERIOD_NS)
    assert t is not None and np.max(np.abs(t - t_true[keep])) <= 1


def test_a_narrow_sensor_gets_no_times() -> None:
    P, _ = _sweep(1.0, start_rad=0.0)
    az = np.arctan2(P[:, 1], P[:, 0])
    assert azimuth_point_times(P[np.abs(az) < 0.6], STAMP_NS, PERIOD_NS) is None  # a 70-degree front view
    assert azimuth_point_times(P[:50], STAMP_NS, PERIOD_NS) is None
    assert azimuth_point_times(P, STAMP_NS, 0) is None
