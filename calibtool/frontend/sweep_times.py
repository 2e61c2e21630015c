"""Per-point times for a spinning LiDAR whose clouds carry no time field.

A spinning LiDAR fires column after column while it turns once per sweep, and drivers store the
points in firing order (unorganized clouds) or beam by beam with the columns in firing order
(organized ones). Either way the azimuth, followed in storage order, turns steadily one way from a
fixed start. Without a time field, a point's time is therefore taken as the sweep's start plus the
fraction of the turn from the start azimuth to its own, times the sweep period:
``t = stamp + period * ((azimuth - start) * direction mod 2 pi) / 2 pi``. The direction is the sign
of the total azimuth change along storage order; the start is the first point's azimuth. A cloud
whose azimuths do not go round (a solid-state or narrow sensor) gets no times.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# The azimuth must advance by at least this much (summed along storage order, in turns).
_MIN_TURNS = 0.8
# ... and cover this fraction of the 5-degree azimuth bins (walls block none of a room's azimuths,
# a sensor blocked by its mast for a few degrees still passes).
_MIN_COVERAGE = 0.8
_BIN_DEG = 5.0
# Points this close (in turns) before the start azimuth are taken as the sweep's first: the start
# and the end of a turn meet there, and the first column is far more common than a last one that
# reaches all the way round.
_SEAM = 0.05 / 360.0


def azimuth_point_times(
    points_xyz: NDArray[np.float32], stamp_ns: int, period_ns: int
) -> NDArray[np.int64] | None:
    """(N,) absolute int64 point times (ns) of a sweep (N, 3) stamped at its start, or None when
    the points do not look like one turn of a spinning LiDAR (see the module doc)."""
    P = np.asarray(points_xyz, float)
    if len(P) < 100 or period_ns <= 0:
        return None
    az = np.arctan2(P[:, 1], P[:, 0])
    step = np.diff(az)
    step = (step + np.pi) % (2 * np.pi) - np.pi
    turns = float(step.sum()) / (2 * np.pi)
    bins = np.unique(np.floor(np.degrees(az) / _BIN_DEG).astype(np.int64))
    if abs(turns) < _MIN_TURNS or len(bins) < _MIN_COVERAGE * 360 / _BIN_DEG:
        return None
    direction = 1.0 if turns > 0 else -1.0
    frac = ((az - az[0]) * direction) % (2 * np.pi) / (2 * np.pi)
    frac[frac > 1.0 - _SEAM] = 0.0  # at the start azimuth (its own beams, rounding): the sweep's start
    return int(stamp_ns) + np.round(frac * period_ns).astype(np.int64)
