"""Keyframe selection by base motion: plane extraction and graph poses only where the robot moved."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.frontend.motion import PoseFunction, relative_motions, turn_rate_excess
from calibtool.frontend.settings import KeyframeSettings

SteadyMask = Callable[[NDArray[np.int64]], NDArray[np.bool_]]
"""(K,) int64 stamps -> (K,) whether the base's motion around each stamp is steady enough for a
keyframe (see :func:`steady_turning`)."""


def steady_turning(
    heading_at: Callable[[NDArray[np.int64]], NDArray[np.float64]],
    half_window_s: float,
    step_s: float,
    max_excess_radps: float,
    accel_allowance_radps2: float = 0.0,
) -> SteadyMask:
    """Stamps whose ``[t - half_window_s, t + half_window_s]`` holds no turn-rate transient above
    ``max_excess_radps`` (:func:`calibtool.frontend.motion.turn_rate_excess` of ``heading_at`` on
    a grid of ``step_s``). The window is searched one step wider on each side, so that a pulse
    across its edge, whose rate would there look like a steady rise, is caught too."""
    w_ns = round((half_window_s + step_s) * 1e9)

    def steady(stamps_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
        t = np.asarray(stamps_ns, np.int64)
        excess = turn_rate_excess(t - w_ns, t + w_ns, heading_at, step_s, accel_allowance_radps2)
        return excess <= max_excess_radps

    return steady


def select_keyframes(
    stamps_ns: ArrayLike,
    T_world_base_at: PoseFunction,
    settings: KeyframeSettings,
    steady: SteadyMask | None = None,
) -> NDArray[np.intp]:
    """Indices (K,) into ``stamps_ns`` (N,) of the keyframes of one sensor.

    The first cloud is a keyframe; a later one is when, since the last keyframe, the base translated
    at least ``min_translation_m``, or turned at least ``min_rotation_rad``, or ``max_interval_s``
    passed. T_world_base_at: base poses as a function of time (e.g. wheel odometry through
    :func:`calibtool.frontend.motion.pose_interpolator`). stamps_ns must be sorted. ``steady``
    (optional): a later cloud where it says False is never a keyframe; the next steady one is.
    """
    stamps = np.asarray(stamps_ns, np.int64).reshape(-1)
    if len(stamps) == 0:
        return np.zeros(0, np.intp)
    Tb = T_world_base_at(stamps)
    ok = np.ones(len(stamps), bool) if steady is None else np.asarray(steady(stamps), bool)
    ok[0] = True
    max_gap_ns = round(settings.max_interval_s * 1e9)
    cos_min = np.cos(settings.min_rotation_rad)
    keys = [0]
    k = 0
    while k < len(stamps) - 1:
        end = min(int(np.searchsorted(stamps, stamps[k] + max_gap_ns)) + 1, len(stamps))
        rel = relative_motions(np.broadcast_to(Tb[k], (end - k - 1, 4, 4)), Tb[k + 1 : end])
        moved = np.linalg.norm(rel[:, :3, 3], axis=1) >= settings.min_translation_m
        turned = (np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0 <= cos_min
        waited = stamps[k + 1 : end] - stamps[k] >= max_gap_ns
        hits = np.flatnonzero((moved | turned | waited) & ok[k + 1 : end])
        if len(hits) == 0:
            later = np.flatnonzero(ok[end:])  # past the longest gap: the next steady cloud
            if not waited.any() or len(later) == 0:
                break
            hits = np.array([end - k - 1 + int(later[0])])
        k = k + 1 + int(hits[0])
        keys.append(k)
    return np.asarray(keys, np.intp)


class KeyframeStream:
    """:func:`select_keyframes` one stamp at a time, for clouds read once in time order.

    ``accept(stamp_ns)`` says whether that cloud is a keyframe; fed the sorted stamps of
    :func:`select_keyframes`, it accepts exactly the clouds that function selects.
    """

    def __init__(
        self, T_world_base_at: PoseFunction, settings: KeyframeSettings, steady: SteadyMask | None = None
    ) -> None:
        self._pose_at = T_world_base_at
        self._steady = steady
        self._max_gap_ns = round(settings.max_interval_s * 1e9)
        self._min_translation_m = settings.min_translation_m
        self._cos_min = np.cos(settings.min_rotation_rad)
        self._last: tuple[int, NDArray[np.float64]] | None = None

    def accept(self, stamp_ns: int) -> bool:
        """Whether the cloud at ``stamp_ns`` (later than every stamp fed before) is a keyframe."""
        T = self._pose_at(np.array([stamp_ns], np.int64))[0]
        if self._last is not None:
            t_key, T_key = self._last
            rel = relative_motions(T_key[None], T[None])[0]
            moved = np.linalg.norm(rel[:3, 3]) >= self._min_translation_m
            turned = (np.trace(rel[:3, :3]) - 1.0) / 2.0 <= self._cos_min
            if not (moved or turned or stamp_ns - t_key >= self._max_gap_ns):
                return False
            if self._steady is not None and not self._steady(np.array([stamp_ns], np.int64))[0]:
                return False
        self._last = (int(stamp_ns), T)
        return True


def select_keyframes_per_sensor(
    stamps_ns_by_sensor: Mapping[str, ArrayLike],
    T_world_base_at: PoseFunction,
    settings: KeyframeSettings,
    steady: SteadyMask | None = None,
) -> dict[str, NDArray[np.intp]]:
    """:func:`select_keyframes` for each sensor's cloud stamps; same keys as the input."""
    return {
        name: select_keyframes(s, T_world_base_at, settings, steady)
        for name, s in stamps_ns_by_sensor.items()
    }
