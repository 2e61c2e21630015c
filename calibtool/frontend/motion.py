"""Trajectories as functions of time, relative motions, motion pairs and their gating.

Frames: ``world`` is the wheel-odometry frame (``odom``), ``base`` the robot base, ``sensor`` a 3D
sensor, ``first`` the sensor's pose at its first frame (origin of its own odometry).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import FrontendError
from calibtool.geometry import interpolate_T, quats_wxyz_from_Ts

PoseFunction = Callable[[ArrayLike], NDArray[np.float64]]
"""Maps query stamps (K,) int64 ns to (K, 4, 4) poses."""


def pose_interpolator(stamps_ns: ArrayLike, T_world_x: ArrayLike, name: str = "trajectory") -> PoseFunction:
    """A function of time interpolating poses (linear translation, slerp rotation).

    stamps_ns: (M,) int64, strictly increasing. T_world_x: (M, 4, 4). The returned function raises
    :class:`FrontendError` for queries outside ``[stamps_ns[0], stamps_ns[-1]]``.
    """
    stamps = np.asarray(stamps_ns, np.int64).reshape(-1)
    Ts = np.asarray(T_world_x, float).reshape(-1, 4, 4)
    if len(stamps) != len(Ts) or len(stamps) == 0:
        raise FrontendError(f"{name}: need as many stamps as poses (>= 1), got {len(stamps)} and {len(Ts)}")
    if np.any(np.diff(stamps) <= 0):
        raise FrontendError(f"{name}: stamps must be strictly increasing; sort and deduplicate them first")
    quats = quats_wxyz_from_Ts(Ts)

    def at(query_ns: ArrayLike) -> NDArray[np.float64]:
        q = np.atleast_1d(np.asarray(query_ns, np.int64))
        if len(q) and (q.min() < stamps[0] or q.max() > stamps[-1]):
            raise FrontendError(
                f"{name}: query times [{q.min()}, {q.max()}] ns outside its span "
                f"[{stamps[0]}, {stamps[-1]}] ns; crop the clouds to the odometry's time range"
            )
        return interpolate_T(stamps, Ts, q, quats)

    return at


def sensor_pose_function(T_world_base_at: PoseFunction, T_base_sensor: ArrayLike) -> PoseFunction:
    """``T_world_sensor(t) = T_world_base(t) @ T_base_sensor`` as a function of time."""
    X = np.asarray(T_base_sensor, float)

    def at(query_ns: ArrayLike) -> NDArray[np.float64]:
        return T_world_base_at(query_ns) @ X

    return at


def relative_motions(T_world_x_i: ArrayLike, T_world_x_j: ArrayLike) -> NDArray[np.float64]:
    """(K, 4, 4) motions ``T_xi_xj = inv(T_world_xi) @ T_world_xj`` of (K, 4, 4) pose pairs."""
    Ti = np.asarray(T_world_x_i, float).reshape(-1, 4, 4)
    Tj = np.asarray(T_world_x_j, float).reshape(-1, 4, 4)
    R_t = np.transpose(Ti[:, :3, :3], (0, 2, 1))
    out = np.repeat(np.eye(4)[None], len(Ti), axis=0)
    out[:, :3, :3] = R_t @ Tj[:, :3, :3]
    out[:, :3, 3] = np.einsum("kab,kb->ka", R_t, Tj[:, :3, 3] - Ti[:, :3, 3])
    return out


def rotvecs(R: ArrayLike) -> NDArray[np.float64]:
    """(K, 3) rotation vectors (axis * angle, radians) of (K, 3, 3) rotation matrices."""
    from scipy.spatial.transform import Rotation  # here: plan-next imports this module, not scipy

    return Rotation.from_matrix(np.asarray(R, float).reshape(-1, 3, 3)).as_rotvec()


@dataclass(frozen=True)
class MotionPairs:
    """Simultaneous relative motions of the base and of one sensor.

    T_base_pairs: (K, 4, 4) ``T_base_i_base_j`` from wheel odometry.
    T_sensor_pairs: (K, 4, 4) ``T_sensor_i_sensor_j`` from the sensor's own odometry.
    index_i, index_j: (K,) indices into the trajectory the pairs were cut from; stamps_ns: (K, 2).
    """

    T_base_pairs: NDArray[np.float64]
    T_sensor_pairs: NDArray[np.float64]
    index_i: NDArray[np.intp]
    index_j: NDArray[np.intp]
    stamps_ns: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.index_i)

    def subset(self, mask: ArrayLike) -> MotionPairs:
        """The pairs selected by a boolean mask (K,) or an index array."""
        m = np.asarray(mask)
        return MotionPairs(
            self.T_base_pairs[m], self.T_sensor_pairs[m], self.index_i[m], self.index_j[m], self.stamps_ns[m]
        )


def pair_indices(stamps_ns: ArrayLike, baseline_s: float, stride_s: float) -> tuple[NDArray, NDArray]:
    """Index pairs (i, j): j is the first frame at least ``baseline_s`` after i; starts ``stride_s`` apart.

    stamps_ns: (N,) int64 sorted. Pairs whose gap exceeds 1.5 x baseline (dropped frames) are skipped.
    """
    t = np.asarray(stamps_ns, np.int64)
    base_ns, stride_ns = round(baseline_s * 1e9), round(stride_s * 1e9)
    if len(t) < 2:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    starts = np.searchsorted(t, np.arange(t[0], t[-1] - base_ns + 1, max(stride_ns, 1)))
    starts = np.unique(starts)
    ends = np.searchsorted(t, t[starts] + base_ns)
    ok = ends < len(t)
    starts, ends = starts[ok], ends[ok]
    ok = (t[ends] - t[starts]) <= 1.5 * base_ns
    return starts[ok].astype(np.intp), ends[ok].astype(np.intp)


def make_motion_pairs(
    stamps_ns: ArrayLike,
    T_world_base: ArrayLike,
    T_first_sensor: ArrayLike,
    baseline_s: float,
    stride_s: float,
) -> MotionPairs:
    """Cut simultaneous base and sensor relative motions over ``baseline_s`` from two trajectories.

    stamps_ns: (N,) int64 sensor frame times; T_world_base: (N, 4, 4) wheel-odometry base poses at
    those times (e.g. ``pose_interpolator(...)(stamps_ns)``); T_first_sensor: (N, 4, 4) sensor poses.
    """
    stamps = np.asarray(stamps_ns, np.int64)
    Tb = np.asarray(T_world_base, float).reshape(-1, 4, 4)
    Ts = np.asarray(T_first_sensor, float).reshape(-1, 4, 4)
    if not len(stamps) == len(Tb) == len(Ts):
        raise FrontendError(
            f"motion pairs need equally many stamps, base and sensor poses, got {len(stamps)}, "
            f"{len(Tb)}, {len(Ts)}"
        )
    i, j = pair_indices(stamps, baseline_s, stride_s)
    return MotionPairs(
        relative_motions(Tb[i], Tb[j]),
        relative_motions(Ts[i], Ts[j]),
        i,
        j,
        np.stack([stamps[i], stamps[j]], axis=1) if len(i) else np.zeros((0, 2), np.int64),
    )


def motion_disagreement(pairs: MotionPairs, T_base_sensor: ArrayLike) -> tuple[NDArray, NDArray]:
    """Per pair, how far the sensor motion is from the base motion seen through ``T_base_sensor``.

    Returns (translation m (K,), rotation rad (K,)) of ``inv(X^-1 A X) B`` (hand-eye residual).
    """
    X = np.asarray(T_base_sensor, float)
    X_inv = np.linalg.inv(X)
    predicted = X_inv[None] @ pairs.T_base_pairs @ X[None]
    E = relative_motions(predicted, pairs.T_sensor_pairs)
    cos = np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.linalg.norm(E[:, :3, 3], axis=1), np.arccos(cos)


def gate_motion_pairs(
    pairs: MotionPairs,
    T_base_sensor: ArrayLike,
    max_translation_disagreement_m: float,
    max_rotation_disagreement_rad: float,
) -> NDArray[np.bool_]:
    """(K,) mask of the sensor motions that agree with wheel odometry within the gates.

    Use with :class:`calibtool.frontend.settings.MotionFactorSettings` before turning pairs into
    motion factors; the sensor odometry of RGB-D clouds fails often (see DOMAIN_NOTES).
    """
    dt, dr = motion_disagreement(pairs, T_base_sensor)
    return (dt <= max_translation_disagreement_m) & (dr <= max_rotation_disagreement_rad)


def turn_rate_excess(
    starts_ns: ArrayLike,
    ends_ns: ArrayLike,
    heading_at: Callable[[NDArray[np.int64]], NDArray[np.float64]],
    step_s: float,
    accel_allowance_radps2: float = 0.0,
) -> NDArray[np.float64]:
    """(K,) how far the turn rate went up and back down within each span, faster than a drive
    follows, rad/s.

    The rate is the heading's difference quotient on a grid of ``step_s`` from each span's start
    (``heading_at``: unwrapped heading in rad at given stamps). Each step's change of rate is
    shrunk towards 0 by ``accel_allowance_radps2 * step_s`` (changes a drive makes by accelerating
    within that allowance do not count); the score is the total variation of what remains beyond
    its net change. A rate that rises or falls monotonically scores 0, and so does a smooth turn
    within the allowance; a short turn command inside the span (a pulse) scores about twice its
    height. Spans shorter than two steps score 0.
    """
    a = np.asarray(starts_ns, np.int64).reshape(-1)
    b = np.asarray(ends_ns, np.int64).reshape(-1)
    out = np.zeros(len(a))
    step_ns = max(round(step_s * 1e9), 1)
    allow = accel_allowance_radps2 * step_s
    n = (b - a) // step_ns
    for i in np.flatnonzero(n >= 2):
        grid = a[i] + step_ns * np.arange(n[i] + 1, dtype=np.int64)
        d = np.diff(np.diff(heading_at(grid)) / step_s)
        d = np.sign(d) * np.maximum(np.abs(d) - allow, 0.0)
        out[i] = max(float(np.abs(d).sum() - abs(d.sum())), 0.0)
    return out
