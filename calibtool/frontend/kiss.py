"""KISS-ICP adapter: the only module that imports ``kiss_icp``.

Our settings are unpacked into kiss-icp's own config here, with every field given explicitly (its
``KISSConfig`` is a pydantic ``BaseSettings`` that would otherwise read ``KISS_ICP_*`` environment
variables and silently drop unknown keys).

Deskewing (kiss-icp 1.x, checked on the installed build): the per-point times are rescaled to
[0, 1] over the frame (min to max) and every point is moved to the frame's *latest* time with a
constant velocity equal to ``last_delta``, the previous frame-to-frame motion. The pose kiss-icp
returns is therefore the pose at the end of the sweep, and :class:`SensorTrajectory` stamps it with
the latest point time. Without deskew (or without per-point time) the pose is stamped with the
cloud's header stamp.

The first frame has no previous motion, so kiss-icp leaves it skewed and it distorts the map every
later frame is registered against (a 1.6 degree heading bias over 20 frames turning 0.6 rad/s in our
tests). We give it a motion: the wheel-odometry prediction over its sweep when a predictor is given,
else the motion kiss-icp finds between the first two frames in a short probe run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from itertools import chain, islice
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import FrontendError
from calibtool.frontend.motion import PoseFunction, pose_interpolator, relative_motions
from calibtool.frontend.settings import FrontendConfig, KissSettings
from calibtool.model import PointCloud

if TYPE_CHECKING:
    from kiss_icp.config import KISSConfig

MotionPredictor = Callable[[int, int], NDArray[np.float64]]
"""(stamp_prev_ns, stamp_ns) -> (4, 4) predicted ``T_sensor_prev_sensor_now``."""


@dataclass(frozen=True)
class SensorTrajectory:
    """A sensor's odometry from its own clouds.

    stamps_ns: (N,) int64 pose times (see the module docstring for which time in a sweep).
    T_first_sensor: (N, 4, 4) sensor poses relative to the sensor at its first registered frame.
    n_points: (N,) points registered per frame (after range filtering and voxelization).
    skipped_stamps_ns: header stamps of clouds skipped as too sparse.
    register_time_s: (N,) wall time of each ``register_frame`` call, seconds.
    """

    sensor_type: str
    stamps_ns: NDArray[np.int64]
    T_first_sensor: NDArray[np.float64]
    n_points: NDArray[np.int64]
    skipped_stamps_ns: NDArray[np.int64]
    register_time_s: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def pose_function(self) -> PoseFunction:
        """``T_first_sensor`` as a function of time, e.g. to deskew sweeps independently of any
        extrinsic (see :func:`calibtool.frontend.planes.deskew_points`)."""
        return pose_interpolator(self.stamps_ns, self.T_first_sensor, f"{self.sensor_type} odometry")


def poses_from_first(kiss_poses: list[NDArray[np.float64]], start: int = 0) -> NDArray[np.float64]:
    """(N - start, 4, 4) kiss-icp poses from index ``start`` on, relative to the first of all
    (:attr:`SensorTrajectory.T_first_sensor`, whose rows ``start:`` they are)."""
    T = np.stack(kiss_poses[start:])
    return np.asarray(np.linalg.inv(kiss_poses[0])[None] @ T, float)


def kiss_config(settings: KissSettings) -> KISSConfig:
    """kiss-icp's config from our :class:`KissSettings`, every field explicit."""
    from kiss_icp.config import KISSConfig
    from kiss_icp.config.config import (
        AdaptiveThresholdConfig,
        DataConfig,
        MappingConfig,
        RegistrationConfig,
    )

    return KISSConfig(
        out_dir="unused",
        data=DataConfig(
            max_range=settings.max_range_m, min_range=settings.min_range_m, deskew=settings.deskew
        ),
        mapping=MappingConfig(
            voxel_size=settings.voxel_size_m, max_points_per_voxel=settings.max_points_per_voxel
        ),
        registration=RegistrationConfig(
            max_num_iterations=settings.max_num_iterations,
            convergence_criterion=settings.convergence_criterion,
            max_num_threads=settings.max_num_threads,
        ),
        adaptive_threshold=AdaptiveThresholdConfig(
            fixed_threshold=settings.fixed_threshold_m,
            initial_threshold=settings.initial_threshold_m,
            min_motion_th=settings.min_motion_th_m,
        ),
    )


def normalized_point_times(point_stamps_ns: NDArray[np.int64] | None) -> NDArray[np.float64]:
    """Per-point times (N,) rescaled to [0, 1] over the frame, or an empty array when unusable.

    Empty (no deskew) when the cloud has no time field or all its points share one time.
    """
    if point_stamps_ns is None or len(point_stamps_ns) == 0:
        return np.zeros(0)
    t = np.asarray(point_stamps_ns, np.int64)
    t0, t1 = int(t.min()), int(t.max())
    if t1 <= t0:
        return np.zeros(0)
    return (t - t0).astype(np.float64) / float(t1 - t0)


def _pose_stamp_ns(cloud: PointCloud, times_used: bool) -> int:
    """Time of the pose kiss-icp returns for ``cloud``: sweep end when deskewed, else the header."""
    if times_used and cloud.point_stamps_ns is not None:
        return int(cloud.point_stamps_ns.max())
    return int(cloud.stamp_ns)


def wheel_motion_predictor(T_world_base_at: PoseFunction, T_base_sensor: ArrayLike) -> MotionPredictor:
    """Predict sensor motion between two times from wheel odometry through an extrinsic (e.g. nominal).

    Returns ``(t_prev_ns, t_ns) -> inv(X) @ inv(T_world_base(t_prev)) @ T_world_base(t) @ X``.
    """
    X = np.asarray(T_base_sensor, float)
    X_inv = np.linalg.inv(X)

    def predict(stamp_prev_ns: int, stamp_ns: int) -> NDArray[np.float64]:
        Tb = T_world_base_at(np.array([stamp_prev_ns, stamp_ns], np.int64))
        return X_inv @ relative_motions(Tb[:1], Tb[1:])[0] @ X

    return predict


def _usable_clouds(
    clouds: Iterable[PointCloud], ks: KissSettings, skipped: list[int]
) -> Iterator[PointCloud]:
    """Clouds in increasing stamp order with enough points; sparse ones go to ``skipped``."""
    last = None
    for cloud in clouds:
        if last is not None and cloud.stamp_ns <= last:
            raise FrontendError(
                f"clouds on {cloud.topic} must come in increasing stamp order, got {cloud.stamp_ns} "
                f"ns after {last} ns"
            )
        last = cloud.stamp_ns
        if len(cloud.points_xyz) < ks.min_points_per_frame:
            skipped.append(int(cloud.stamp_ns))
            continue
        yield cloud


def _frame_inputs(cloud: PointCloud, ks: KissSettings) -> tuple[NDArray, NDArray, int]:
    """(points (N, 3) float64, normalized times (N,) or (0,), pose stamp ns) of one cloud."""
    times = normalized_point_times(cloud.point_stamps_ns) if ks.deskew else np.zeros(0)
    frame = np.ascontiguousarray(cloud.points_xyz, dtype=np.float64)
    return frame, times, _pose_stamp_ns(cloud, len(times) > 0)


def _first_frame_motion(
    first_two: list[PointCloud], ks: KissSettings, predict_motion: MotionPredictor | None
) -> NDArray[np.float64]:
    """Motion to deskew the first frame with (see the module docstring); identity when not deskewing."""
    _, times0, stamp0 = _frame_inputs(first_two[0], ks)
    if len(times0) == 0:
        return np.eye(4)
    if predict_motion is not None and ks.seed_with_wheel_odometry:
        t_start = int(first_two[0].point_stamps_ns.min())  # type: ignore[union-attr]
        return np.asarray(predict_motion(t_start, stamp0), float)
    from kiss_icp.kiss_icp import KissICP

    probe = KissICP(config=kiss_config(ks))
    for cloud in first_two:
        frame, times, _ = _frame_inputs(cloud, ks)
        probe.register_frame(frame, times)
    return np.array(probe.last_delta, float)


def run_sensor_odometry(
    clouds: Iterable[PointCloud],
    sensor_type: str,
    settings: FrontendConfig,
    predict_motion: MotionPredictor | None = None,
    on_pose: Callable[[list[int], list[NDArray[np.float64]]], None] | None = None,
) -> SensorTrajectory:
    """Run KISS-ICP over one sensor's clouds (in time order) and return its trajectory.

    sensor_type: ``"lidar"`` or ``"rgbd"``, selects ``settings.kiss.<type>``. predict_motion: optional
    wheel-odometry prediction (see :func:`wheel_motion_predictor`) seeding each frame's initial guess
    and deskew motion, used when ``seed_with_wheel_odometry`` is set. on_pose: called after each
    registered frame with the pose stamps and kiss-icp poses so far (its poses are final once
    returned: a caller may use the trajectory up to there while the rest is registered). Raises
    :class:`FrontendError` when clouds are out of order or fewer than two frames can be registered.
    """
    from kiss_icp.kiss_icp import KissICP

    ks = settings.kiss.for_type(sensor_type)
    skipped: list[int] = []
    usable = _usable_clouds(clouds, ks, skipped)
    first_two = list(islice(usable, 2))
    if len(first_two) < 2:
        raise FrontendError(
            f"sensor odometry needs at least 2 clouds with >= {ks.min_points_per_frame} points, "
            f"got {len(first_two)} ({len(skipped)} skipped as sparse); check the topic and "
            "min_points_per_frame"
        )
    seeding = predict_motion is not None and ks.seed_with_wheel_odometry
    odom = KissICP(config=kiss_config(ks))
    odom.last_delta = _first_frame_motion(first_two, ks, predict_motion)
    stamps: list[int] = []
    poses: list[NDArray[np.float64]] = []
    n_points: list[int] = []
    durations: list[float] = []
    for cloud in chain(first_two, usable):
        frame, times, stamp = _frame_inputs(cloud, ks)
        if seeding and stamps:
            odom.last_delta = np.asarray(predict_motion(stamps[-1], stamp), float)  # type: ignore[misc]
        t0 = time.perf_counter()
        _, source = odom.register_frame(frame, times)
        durations.append(time.perf_counter() - t0)
        stamps.append(stamp)
        poses.append(np.array(odom.last_pose, float))
        n_points.append(len(source))
        if on_pose is not None:
            on_pose(stamps, poses)
    return SensorTrajectory(
        sensor_type=str(getattr(sensor_type, "value", sensor_type)),
        stamps_ns=np.asarray(stamps, np.int64),
        T_first_sensor=poses_from_first(poses),
        n_points=np.asarray(n_points, np.int64),
        skipped_stamps_ns=np.asarray(skipped, np.int64),
        register_time_s=np.asarray(durations, float),
    )
