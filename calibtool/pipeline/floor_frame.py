"""Where the floor is in the base frame, and which frame the wheel odometry is given for.

The data determine each sensor's height above the floor, not the base frame's own height: the z of
an extrinsic in ``base_link`` is that height plus the floor's z in ``base_link``. REP-120 robots
publish ``base_footprint`` (the base's projection on the floor) and ``base_footprint -> base_link``
with a fixed height; their odometry's child frame is often ``base_footprint``. Resolution order:
the config (``frontend.floor.z_base_m``), the log's TF tree (a footprint frame rigidly attached to
the base frame, static or constant on ``/tf``), else the assumption that the base frame lies on the
floor, stated in the result.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig
from calibtool.errors import LogError, TransformError
from calibtool.geometry import pose_error
from calibtool.io import TfBuffer

FOOTPRINT_FRAMES = ("base_footprint",)
# A transform on /tf counts as constant within these bounds over the log.
_CONSTANT_M = 1e-3
_CONSTANT_RAD = np.radians(0.1)
# A footprint frame tilted more than this against the base frame is not taken as the floor.
_LEVEL_RAD = np.radians(1.0)

FloorSource = Literal["config", "tf", "assumed"]


@dataclass(frozen=True)
class FloorFrame:
    """The floor in the base frame and the odometry's frame.

    z_base_m: the floor plane's height in the base frame (m; -0.12 for a base_link 0.12 m up).
    source: 'config', 'tf' or 'assumed' (base frame on the floor). statement: one line for the
    result. T_odomchild_base: (4, 4) the base frame in the odometry's child frame when the
    odometry is given for another frame (e.g. base_footprint), else None.
    """

    z_base_m: float
    source: FloorSource
    statement: str
    odom_child_frame: str = ""
    T_odomchild_base: NDArray[np.float64] | None = None


def _rigid(tf: TfBuffer, target: str, source: str) -> NDArray[np.float64] | None:
    """``T_target_source`` when the chain between them is static or constant over the log; None
    when there is no chain; LogError when it moves (a joint, not a mounting)."""
    try:
        path = tf.chain(target, source)
    except TransformError:
        return None
    edges = {(e.parent, e.child): e for e in tf.edges()}
    on_path = [edges.get((a, b)) or edges.get((b, a)) for a, b in pairwise(path)]
    dynamic = [e for e in on_path if e is not None and not e.is_static]
    if not dynamic:
        return tf.lookup(target, source)
    lo, hi = max(e.start_ns for e in dynamic), min(e.end_ns for e in dynamic)
    if hi < lo:
        return None
    Ts = tf.lookup_many(target, source, np.linspace(lo, hi, 25).astype(np.int64))
    errs = np.array([pose_error(T, Ts[0]) for T in Ts])
    d_m, d_rad = errs.max(axis=0)
    if d_m > _CONSTANT_M or d_rad > _CONSTANT_RAD:
        raise LogError(
            f"the transform {target} -> {source} on /tf moves during the log ({1e3 * d_m:.1f} mm / "
            f"{np.degrees(d_rad):.2f} deg); calibtool needs it rigid: set robot.base_frame to the frame "
            "the sensors are mounted on, or frontend.floor.z_base_m"
        )
    return Ts[0]


def resolve_floor(cfg: CalibConfig, tf: TfBuffer, base_frame: str, odom_child_frame: str) -> FloorFrame:
    """The floor's height in ``base_frame`` and the odometry frame's offset (see module doc)."""
    child = odom_child_frame.lstrip("/")
    T_child_base = None
    if child and child != base_frame:
        T_child_base = _rigid(tf, child, base_frame)
    z_cfg = cfg.frontend.floor.z_base_m
    if z_cfg is not None:
        return FloorFrame(
            float(z_cfg),
            "config",
            f"z measured from the floor at z = {z_cfg:+.3f} m in {base_frame} (frontend.floor.z_base_m)",
            child,
            T_child_base,
        )
    candidates = [f for f in (child, *FOOTPRINT_FRAMES) if f and f != base_frame]
    for frame in dict.fromkeys(candidates):
        T_base_fp = _rigid(tf, base_frame, frame)
        if T_base_fp is None:
            continue
        tilt = float(np.arccos(np.clip(T_base_fp[2, 2], -1.0, 1.0)))
        if tilt > _LEVEL_RAD:
            continue
        z = float(T_base_fp[2, 3])
        return FloorFrame(
            z,
            "tf",
            f"z measured from the floor, taken at {frame} (the TF tree puts {base_frame} "
            f"{-z:.3f} m above it)",
            child,
            T_child_base,
        )
    return FloorFrame(
        0.0,
        "assumed",
        f"z measured from the floor, assuming {base_frame} lies on it; set frontend.floor.z_base_m "
        f"(the floor's z in {base_frame}, e.g. -0.12 for a {base_frame} 0.12 m up) if it does not",
        child,
        T_child_base,
    )
