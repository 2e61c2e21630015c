"""TUM trajectory files: ``t x y z qx qy qz qw`` per line, ``t`` in seconds (as evo reads them).

Stamps are written from integer nanoseconds with all nine decimals, so no precision is lost.
"""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial.transform import Rotation

from calibtool.result import TrajectoryOut


def tum_filename(traj: TrajectoryOut) -> str:
    """``trajectory_<log>_<label>.tum`` with characters other than letters, digits, ``._-`` as ``_``."""

    def safe(text: str) -> str:
        return re.sub(r"[^A-Za-z0-9._-]", "_", text) or "_"

    return f"trajectory_{safe(traj.name)}_{safe(traj.label)}.tum"


def seconds_text(stamp_ns: int) -> str:
    """Integer nanoseconds as decimal seconds with nine decimals, exactly (``1.000000002``)."""
    sign = "-" if stamp_ns < 0 else ""
    whole, frac = divmod(abs(int(stamp_ns)), 1_000_000_000)
    return f"{sign}{whole}.{frac:09d}"


def tum_text(traj: TrajectoryOut) -> str:
    """The TUM text of one trajectory: a ``#`` header line, then one pose per line."""
    quat = (
        Rotation.from_matrix(traj.T_odom_base[:, :3, :3]).as_quat()
        if len(traj.stamps_ns)
        else np.empty((0, 4))
    )
    quat[quat[:, 3] < 0] *= -1.0
    xyz = traj.T_odom_base[:, :3, 3]
    lines = [f"# {traj.name} {traj.label}: base_link in odom; t x y z qx qy qz qw (s, m)"]
    for stamp, p, q in zip(traj.stamps_ns, xyz, quat, strict=True):
        values = " ".join(repr(float(v)) for v in (*p, *q))
        lines.append(f"{seconds_text(int(stamp))} {values}")
    return "\n".join(lines) + "\n"
