"""The simulation run: plan everything from the specs, then write every message in time order.

:func:`prepare` derives the true trajectory, the encoder odometry, the true and nominal extrinsics
and the sensor models (all random draws come from per-purpose streams of one seed, so adding a
sensor does not change the others' noise). :func:`write_messages` merges all streams by receive
time and writes them through a :class:`calibtool.io.writer.LogWriter`; clouds and laser scans are
ray-cast on one worker thread a few frames ahead of the writer (same bytes as a serial run: each
sensor's random stream is consumed in the same order). Optional faults (walking people, wheel
slip, lost messages) are decided in :func:`prepare` too (:class:`calibtool.sim.faults.Faults`); a
lost cloud is still measured, so the clouds that are written do not depend on which ones were lost.
"""

from __future__ import annotations

import zlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import islice
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from calibtool.geometry import make_T, xyz_quat_from_T
from calibtool.model import TransformStamped
from calibtool.sim.extrinsics import SensorExtrinsics, sensor_extrinsics
from calibtool.sim.faults import DroppedStream, Faults, drop_mask
from calibtool.sim.motion import Trajectory, plan_trajectory
from calibtool.sim.odometry import OdometryStream, generate_slip_bursts, simulate_odometry
from calibtool.sim.people import people_record, resolve_people
from calibtool.sim.sensors import (
    CloudFrame,
    DepthCameraSim,
    Laser2dSim,
    LidarSim,
    ScanFrame,
    SensorFrame,
    SensorSim,
)
from calibtool.sim.specs import Laser2dSpec, LidarSpec, MotionSpec, RgbdSpec, RobotSpec, StartPose, WorldSpec
from calibtool.sim.world import World

if TYPE_CHECKING:
    from calibtool.io.writer import LogWriter

#: log start, ns since the epoch (2023-11-14T22:13:20Z): fixed so equal inputs give equal bytes
START_TIME_NS = 1_700_000_000_000_000_000
#: (x y z rotX rotY rotZ) covariance diagonals as a ROS diff_drive_controller publishes them
POSE_COV_DIAG = (1e-3, 1e-3, 1e6, 1e6, 1e6, 3e-2)
TWIST_COV_DIAG = (1e-3, 1e-3, 1e6, 1e6, 1e6, 3e-2)

ProgressFn = Callable[[float], None]
#: clouds measured ahead of the writer (bounded memory: a few frames)
LOOKAHEAD_FRAMES = 4
#: time step of the path checks (collisions, people on the footprint), ns
PATH_CHECK_STEP_NS = 50_000_000
#: the /tf topic of the odometry transforms
TF_TOPIC = "/tf"


def stream_rng(seed: int, purpose: str) -> np.random.Generator:
    """Independent random stream for one purpose (e.g. ``"sensor:re05"``) of a seed."""
    return np.random.default_rng([int(seed), zlib.crc32(purpose.encode())])


def _rz(yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


@dataclass(frozen=True)
class SimulationSetup:
    """Everything of a run but the writing. Times are ns from the log start unless ``_abs``."""

    world: World
    robot: RobotSpec
    motion: MotionSpec
    start_pose: StartPose
    seed: int
    trajectory: Trajectory
    odometry: OdometryStream
    extrinsics: dict[str, SensorExtrinsics]
    sensors: dict[str, SensorSim]
    start_time_ns: int = START_TIME_NS
    meta: dict[str, object] = field(default_factory=dict)
    faults: Faults = field(default_factory=Faults)

    @property
    def duration_ns(self) -> int:
        """Recording length, ns."""
        return self.trajectory.duration_ns

    @property
    def T_world_odom(self) -> NDArray[np.float64]:
        """(4, 4) odom frame in the world: the start pose, at base_link height above the floor."""
        sp = self.start_pose
        return make_T(_rz(np.array([sp.yaw_rad]))[0], [sp.xy_m[0], sp.xy_m[1], self.robot.base_link_height_m])

    def world_poses(self, t_ns: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """True planar base_link poses in the world at times (K,) ns: yaw (K,) rad, position (K, 3) m."""
        yaw, xy = _planar_in_world(self.trajectory, self.start_pose, t_ns)
        z = np.full(len(xy), self.robot.base_link_height_m)
        return yaw, np.column_stack([xy, z])


def prepare(
    world: WorldSpec,
    robot: RobotSpec,
    motion: MotionSpec,
    *,
    seed: int,
    duration_s: float | None = None,
    start_pose: StartPose | None = None,
    check_collisions: bool = True,
) -> SimulationSetup:
    """Plan a run: true trajectory, people, faults, odometry, extrinsics, sensors; check the path is
    collision-free (people are not obstacles)."""
    sp = start_pose or world.start_pose
    traj = plan_trajectory(motion, duration_s)
    t_check = np.arange(0, traj.duration_ns + 1, PATH_CHECK_STEP_NS, dtype=np.int64)
    robot_xy = _planar_in_world(traj, sp, t_check)[1]
    crowd_seed = seed if world.crowd is None or world.crowd.seed is None else world.crowd.seed
    people = resolve_people(
        world, stream_rng(crowd_seed, "crowd"), robot_xy, t_check, robot.footprint_radius_m
    )
    w = World(world, people=people)
    drive = robot.drive
    bursts = list(drive.slip_bursts)
    if drive.slip is not None:
        slip_seed = seed if drive.slip.seed is None else drive.slip.seed
        bursts += generate_slip_bursts(drive.slip, traj.duration_ns, stream_rng(slip_seed, "slip"))
    bursts.sort(key=lambda b: b.start_s)
    odom = simulate_odometry(traj, drive, stream_rng(seed, "drive"), slip_bursts=bursts)
    extr: dict[str, SensorExtrinsics] = {}
    sims: dict[str, SensorSim] = {}
    for name, spec in robot.sensors.items():
        e = sensor_extrinsics(name, spec, robot.nominal_error, stream_rng(seed, f"nominal:{name}"))
        extr[name] = e
        sims[name] = _sensor_sim(name, spec, e.T_base_frame_true, stream_rng(seed, f"sensor:{name}"))
    faults = Faults(
        tuple(bursts),
        _dropped_streams(robot, odom, sims, traj.duration_ns, seed),
        tuple(people_record(people.persons, robot_xy, t_check, robot.footprint_radius_m)),
    )
    setup = SimulationSetup(w, robot, motion, sp, seed, traj, odom, extr, sims, faults=faults)
    if check_collisions:
        w.check_path(robot_xy, t_check.astype(np.float64) * 1e-9, robot.footprint_radius_m)
    return setup


def _sensor_sim(
    name: str,
    spec: LidarSpec | RgbdSpec | Laser2dSpec,
    T_base_frame: NDArray[np.float64],
    rng: np.random.Generator,
) -> SensorSim:
    """The sensor model of a spec, with its true cloud-frame pose in base_link (4, 4)."""
    if isinstance(spec, LidarSpec):
        return LidarSim(name, spec, T_base_frame, rng)
    if isinstance(spec, Laser2dSpec):
        return Laser2dSim(name, spec, T_base_frame, rng)
    return DepthCameraSim(name, spec, T_base_frame, rng)


def _planar_in_world(
    traj: Trajectory, start_pose: StartPose, t_ns: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """True base_link yaw (K,) rad and position (K, 2) m in the world at times (K,) ns."""
    xyy = traj.sample(t_ns)
    c, s = np.cos(start_pose.yaw_rad), np.sin(start_pose.yaw_rad)
    x = start_pose.xy_m[0] + c * xyy[:, 0] - s * xyy[:, 1]
    y = start_pose.xy_m[1] + s * xyy[:, 0] + c * xyy[:, 1]
    return xyy[:, 2] + start_pose.yaw_rad, np.column_stack([x, y])


def _dropped_streams(
    robot: RobotSpec, odom: OdometryStream, sims: dict[str, SensorSim], duration_ns: int, seed: int
) -> dict[str, DroppedStream]:
    """Lost-message masks of every topic whose drop_fraction is above 0 (one random stream per topic)."""
    out: dict[str, DroppedStream] = {}
    drive = robot.drive
    if drive.drop_fraction > 0:
        topics = [
            *([drive.odom_topic] if drive.publish_odometry else []),
            *([TF_TOPIC] if drive.publish_tf else []),
            drive.joint_state_topic,
        ]
        for topic in topics:
            lost = drop_mask(len(odom.stamps_ns), drive.drop_fraction, stream_rng(seed, f"drop:{topic}"))
            out[topic] = DroppedStream(topic, odom.stamps_ns, lost)
    for sim in sims.values():
        spec = sim.spec
        if spec.drop_fraction > 0:
            stamps = sim.frame_stamps_ns(duration_ns) + _stamp_error_ns(sim)
            lost = drop_mask(len(stamps), spec.drop_fraction, stream_rng(seed, f"drop:{spec.topic}"))
            out[spec.topic] = DroppedStream(spec.topic, stamps, lost)
    return out


def _quat_z(yaw: float) -> NDArray[np.float64]:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _stamp_error_ns(sim: SensorSim) -> int:
    """Header stamp minus true acquisition time of a sensor's frames (``stamp_error_s``), ns."""
    return round(sim.spec.stamp_error_s * 1e9)


def _measured_in_order(setup: SimulationSetup, sensor_events: list[tuple[str, int]]) -> Iterator[SensorFrame]:
    """The clouds and scans of ``sensor_events`` (sensor, stamp ns), in order, measured a few frames ahead.

    Ray casting runs on one worker thread (it releases the GIL) while the caller serializes and
    compresses; each sensor's random stream is still consumed in the same order, so the output does
    not depend on the timing.
    """

    def measure(event: tuple[str, int]) -> SensorFrame:
        name, stamp_ns = event
        return setup.sensors[name].measure(stamp_ns, setup.world, setup.world_poses)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="calibtool-raycast") as pool:
        todo = iter(sensor_events)
        pending: deque[Future[SensorFrame]] = deque(
            pool.submit(measure, e) for e in islice(todo, LOOKAHEAD_FRAMES)
        )
        while pending:
            frame = pending.popleft().result()
            nxt = next(todo, None)
            if nxt is not None:
                pending.append(pool.submit(measure, nxt))
            yield frame


def _write_cloud(writer: LogWriter, frame: CloudFrame, t0: int, err_ns: int) -> None:
    """One cloud: header stamp shifted by the stamp error, received no earlier than stamped."""
    writer.write_pointcloud(
        frame.topic,
        t0 + frame.stamp_ns + err_ns,
        frame.frame_id,
        frame.points_xyz,
        point_time_offsets_ns=frame.t_offsets_ns,
        intensity=frame.intensity,
        organized_hw=frame.organized_hw,
        log_time_ns=t0 + frame.log_ns + max(err_ns, 0),
    )


def _write_scan(writer: LogWriter, frame: ScanFrame, t0: int, err_ns: int) -> None:
    """One laser scan: header stamp shifted by the stamp error, received no earlier than stamped."""
    writer.write_laser_scan(
        frame.topic,
        t0 + frame.stamp_ns + err_ns,
        frame.frame_id,
        angle_min_rad=frame.angle_min_rad,
        angle_max_rad=frame.angle_max_rad,
        angle_increment_rad=frame.angle_increment_rad,
        time_increment_s=frame.time_increment_s,
        scan_time_s=frame.scan_time_s,
        range_min_m=frame.range_min_m,
        range_max_m=frame.range_max_m,
        ranges_m=frame.ranges_m,
        intensities=frame.intensities,
        log_time_ns=t0 + frame.log_ns + max(err_ns, 0),
    )


def write_messages(
    setup: SimulationSetup, writer: LogWriter, progress: ProgressFn | None = None
) -> dict[str, int]:
    """Write /tf_static, odometry, /tf, joint states and every sensor cloud and scan in receive-time
    order, leaving out the messages ``setup.faults`` marks as lost. Without ``publish_odometry``
    the odometry is on /tf only (same poses, no nav_msgs/Odometry topic).

    Returns the number of returns (valid points, valid ranges) written per sensor.
    """
    robot = setup.robot
    t0 = setup.start_time_ns
    base = robot.base_frame
    statics = []
    for e in setup.extrinsics.values():
        t, q = xyz_quat_from_T(e.T_base_frame_nominal)
        statics.append(TransformStamped(t0, base, e.frame_id, t, q, True))
    odom_child = robot.footprint_frame or base  # REP-120: odom -> base_footprint -> base_link
    if robot.footprint_frame:
        up = np.array([0.0, 0.0, robot.base_link_height_m])
        statics.append(TransformStamped(t0, robot.footprint_frame, base, up, np.array([0, 0, 0, 1.0]), True))
    writer.write_tf(statics, static=True, log_time_ns=t0)

    # events: (log time, priority, stream, index); priority keeps same-time messages in a fixed order
    events: list[tuple[int, int, str, int]] = []
    for k, st in enumerate(setup.odometry.stamps_ns.tolist()):
        events.append((st, 0, "", k))
    sensor_order = list(setup.sensors)
    frame_stamps: dict[str, NDArray[np.int64]] = {}
    for prio, name in enumerate(sensor_order, start=1):
        sim = setup.sensors[name]
        stamps = sim.frame_stamps_ns(setup.duration_ns)
        frame_stamps[name] = stamps
        span = sim.receive_delay_ns + max(_stamp_error_ns(sim), 0)  # received no earlier than stamped
        events.extend((int(s) + span, prio, name, k) for k, s in enumerate(stamps.tolist()))
    events.sort()

    sensor_events = [(stream, int(frame_stamps[stream][k])) for _, _, stream, k in events if stream]
    frames = _measured_in_order(setup, sensor_events)
    faults = setup.faults
    n_odom = len(setup.odometry.stamps_ns)
    lost_odom = faults.lost(robot.drive.odom_topic, n_odom)
    lost_tf = faults.lost(TF_TOPIC, n_odom)
    lost_joints = faults.lost(robot.drive.joint_state_topic, n_odom)
    lost_cloud = {n: faults.lost(setup.sensors[n].spec.topic, len(frame_stamps[n])) for n in sensor_order}
    points: dict[str, int] = dict.fromkeys(sensor_order, 0)
    pose_cov = np.diag(POSE_COV_DIAG)
    twist_cov = np.diag(TWIST_COV_DIAG)
    od = setup.odometry
    drive = robot.drive
    total = max(setup.duration_ns, 1)
    last_report = -1.0
    for log_ns, _, stream, k in events:
        if stream == "":
            st = t0 + int(od.stamps_ns[k])
            pos = np.array([od.x_m[k], od.y_m[k], 0.0])
            q = _quat_z(float(od.yaw_rad[k]))
            if drive.publish_odometry and not lost_odom[k]:
                writer.write_odometry(
                    drive.odom_topic,
                    st,
                    robot.odom_frame,
                    odom_child,
                    pos,
                    q,
                    [od.v_mps[k], 0.0, 0.0],
                    [0.0, 0.0, od.w_radps[k]],
                    pose_cov=pose_cov,
                    twist_cov=twist_cov,
                )
            if drive.publish_tf and not lost_tf[k]:
                writer.write_tf(
                    [TransformStamped(st, robot.odom_frame, odom_child, pos, q, False)], static=False
                )
            if not lost_joints[k]:
                writer.write_joint_state(
                    drive.joint_state_topic,
                    st,
                    [drive.left_joint, drive.right_joint],
                    od.wheel_angle_rad[k],
                    od.wheel_rate_radps[k],
                )
        else:
            frame = next(frames)  # measured even when lost: the sensor's noise stream stays in step
            if not lost_cloud[stream][k]:
                err_ns = _stamp_error_ns(setup.sensors[stream])
                if isinstance(frame, ScanFrame):
                    _write_scan(writer, frame, t0, err_ns)
                else:
                    _write_cloud(writer, frame, t0, err_ns)
                points[stream] += frame.n_valid
        if progress is not None:
            frac = min(1.0, log_ns / total)
            if frac - last_report >= 0.01:
                progress(frac)
                last_report = frac
    if progress is not None:
        progress(1.0)
    return points
