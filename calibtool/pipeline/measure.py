"""Front end of one log: wheel odometry, sensor odometry, keyframes, planes and the initial guesses.

Reads the log once per sensor. A sensor that runs KISS-ICP (:func:`needs_sensor_odometry`) has its
keyframes' planes extracted while KISS-ICP runs, each keyframe as soon as its sweep lies inside the
trajectory registered so far (one frame later: the deskew then interpolates exactly as over the
whole trajectory); with more than one job, idle workers extract them. Memory is bounded by the
keyframes, not by the log's length.
"""

from __future__ import annotations

import bisect
import multiprocessing
import queue
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.config import CalibConfig
from calibtool.errors import FrontendError, LogError
from calibtool.frontend.floor import find_floor_in_sensor
from calibtool.frontend.handeye import HandEyeInit, ParamStatus, init_extrinsic
from calibtool.frontend.keyframes import KeyframeStream, SteadyMask, select_keyframes, steady_turning
from calibtool.frontend.kiss import (
    SensorTrajectory,
    poses_from_first,
    run_sensor_odometry,
    wheel_motion_predictor,
)
from calibtool.frontend.lines import SCAN_UNSEEN_PARAMS, extract_lines
from calibtool.frontend.motion import (
    PoseFunction,
    make_motion_pairs,
    pose_interpolator,
    relative_motions,
    sensor_pose_function,
)
from calibtool.frontend.planes import deskew_points, extract_planes
from calibtool.frontend.sweep_times import azimuth_point_times
from calibtool.geometry import (
    PARAM_NAMES_6DOF,
    T_from_vec6,
    Ts_from_xyz_quat,
    pose_error,
    rotation_angle_rad,
    vec6_from_T,
)
from calibtool.io import Log, Loss, load_joint_states, load_odometry, load_tf_odometry, open_log
from calibtool.model import PlaneObs, PointCloud
from calibtool.pipeline.discover import LogSetup, SensorSetup
from calibtool.solver.odometry import OdometryIntegrator

Progress = Callable[[float, str], None]
MAP_POINTS_PER_KEYFRAME = 400


@dataclass(frozen=True)
class OdometryCorrection:
    """A solved wheel-odometry bias (``model``'s parameters ``omega`` in its order, see
    :mod:`calibtool.solver.odometry`) to integrate the raw wheel odometry with."""

    model: str
    omega: tuple[float, ...]
    track_width_m: float | None = None


@dataclass(frozen=True)
class WheelOdometry:
    """The log's wheel odometry: stamps_ns (N,), T_odom_base (N, 4, 4); wheel angles (N, 2) rad
    [left, right] for the diff_drive model, else None."""

    stamps_ns: NDArray[np.int64]
    T_odom_base: NDArray[np.float64]
    wheel_angles_rad: NDArray[np.float64] | None

    def pose_function(self) -> PoseFunction:
        """``T_odom_base`` as a function of time (built once: every keyframe interval uses it)."""
        return self._pose_at

    @cached_property
    def _pose_at(self) -> PoseFunction:
        return pose_interpolator(self.stamps_ns, self.T_odom_base, "wheel odometry")

    def contains(self, stamps_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
        return (stamps_ns >= self.stamps_ns[0]) & (stamps_ns <= self.stamps_ns[-1])

    def corrected(self, correction: OdometryCorrection) -> WheelOdometry:
        """The same odometry integrated sample by sample with the bias ``correction`` (the solver's
        own integration, :class:`calibtool.solver.odometry.OdometryIntegrator`), from the first
        pose: planar poses at the same stamps. A LiDAR measured again deskews its sweeps with it:
        the raw odometry's turn, 1 % off with a 1 % wrong track width, turned each 11 deg sweep of
        a 4 Hz LiDAR on a figure-eight a tenth of a degree too little or too much, which left its
        clock offset 1.4 ms off and the depth cameras' yaws 0.03 deg on noise-free hall logs
        (``bench/probe_lidar_sweep.py --hall-cell``)."""
        n = len(self.stamps_ns)
        if n < 2:
            return self
        t0, t1 = int(self.stamps_ns[0]), int(self.stamps_ns[-1])
        if correction.model == "twist_scale":
            inc = planar_increments(self, t0, t1)
        elif self.wheel_angles_rad is not None:
            inc = wheel_increments(self, t0, t1)
        else:
            return self
        steps = OdometryIntegrator(correction.model, list(inc[:, None, :]), None, correction.track_width_m)
        motion = steps.integrate(np.asarray(correction.omega, float))
        T0 = self.T_odom_base[0]
        th0 = float(np.arctan2(T0[1, 0], T0[0, 0]))
        heading = th0 + np.concatenate([[0.0], np.cumsum(motion.theta)])
        c, s = np.cos(heading[:-1]), np.sin(heading[:-1])
        step_xy = np.column_stack(
            [c * motion.t[:, 0] - s * motion.t[:, 1], s * motion.t[:, 0] + c * motion.t[:, 1]]
        )
        xy = T0[:2, 3] + np.concatenate([np.zeros((1, 2)), np.cumsum(step_xy, axis=0)])
        ch, sh = np.cos(heading), np.sin(heading)
        T = np.tile(np.eye(4), (len(heading), 1, 1))
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = ch, -sh, sh, ch
        T[:, :2, 3], T[:, 2, 3] = xy, T0[2, 3]
        return WheelOdometry(self.stamps_ns, T, self.wheel_angles_rad)

    def heading_at(self, stamps_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """The base's unwrapped heading in odom, rad, linearly interpolated at ``stamps_ns``."""
        stamps, heading = self._heading
        return np.interp(np.asarray(stamps_ns, np.float64), stamps, heading)

    @cached_property
    def _heading(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(stamps as float, unwrapped heading): built once, every keyframe candidate asks."""
        R = self.T_odom_base[:, :2, :2]
        return self.stamps_ns.astype(np.float64), np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


@dataclass
class SensorMeasurements:
    """What the front end got from one sensor of one log."""

    setup: SensorSetup
    trajectory: SensorTrajectory | None
    keyframe_stamps_ns: NDArray[np.int64]
    planes: list[PlaneObs]
    init: HandEyeInit | None
    map_points: dict[int, NDArray[np.float32]] = field(default_factory=dict)
    n_clouds: int = 0
    notes: list[str] = field(default_factory=list)
    guess: NDArray[np.float64] | None = None
    """The extrinsic the front end worked with (None: the setup's ``T_base_sensor_init``)."""
    clouds_outside: int = 0
    """Clouds left out: outside the odometry's time span, or empty."""
    time_shift_s: float = 0.0
    """Added to the sensor's stamps before anything was measured (its clock offset as known then):
    the solver's offset for this sensor is relative to it."""
    losses: list[Loss] = field(default_factory=list)
    """Unreadable regions met by a reader of its own (a forked worker's), beside the log's."""
    guess_deskew_turns_rad: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    """Per keyframe sweep that the wheel odometry deskewed through ``guess`` (its own odometry
    disagreed, or there was none): the angle the sensor turned over it, rad. Such a sweep carries
    the guess's errors into its planes while it turns (``frontend.reseed.turning_sweep_rad``)."""

    @property
    def T_base_sensor_start(self) -> NDArray[np.float64]:
        """Where the solve starts: each parameter the initialization determined, the guess for the rest.

        A parameter the motion cannot determine (x and y on a straight drive, say) keeps the
        hand-measured value: the closed form's value there is arbitrary.
        """
        guess = self.setup.T_base_sensor_init if self.guess is None else self.guess
        nominal = vec6_from_T(guess)
        if self.init is None:
            return guess
        v = vec6_from_T(self.init.T_base_sensor)
        held = held_pose_params(self.setup)
        for k, name in enumerate(PARAM_NAMES_6DOF):
            if self.init.status.get(name) != ParamStatus.OBSERVABLE or name in held:
                v[k] = nominal[k]
        return T_from_vec6(v)


@dataclass
class LogMeasurements:
    """Everything the front end extracted from one log."""

    name: str
    setup: LogSetup
    odometry: WheelOdometry
    sensors: dict[str, SensorMeasurements]
    timing_s: dict[str, float] = field(default_factory=dict)
    loss_notes: list[str] = field(default_factory=list)
    """One line per region of the log that could not be read (solved on the rest)."""


def load_wheel_odometry(log: Log, setup: LogSetup, cfg: CalibConfig) -> WheelOdometry:
    """Odometry poses (deduplicated, time-sorted) and, for diff_drive, wheel angles at the same stamps."""
    if setup.odom_tf_frames is not None:
        track = load_tf_odometry(log, *setup.odom_tf_frames)
    else:
        track = load_odometry(log, setup.odom_topic)
    stamps, idx = np.unique(track.stamps_ns, return_index=True)
    where = ", ".join(map(str, log.paths))
    if len(stamps) < 2:
        raise LogError(
            f"odometry topic {setup.odom_topic} in {where} has {len(stamps)} distinct stamps; need >= 2"
        )
    pos, quat = track.positions_xyz[idx], track.quats_xyzw[idx]
    bad = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
    bad |= np.linalg.norm(np.where(np.isfinite(quat), quat, 0.0), axis=1) < 1e-9
    if bad.all():
        raise LogError(f"odometry topic {setup.odom_topic} in {where} has no finite pose")
    stamps, pos, quat = stamps[~bad], pos[~bad], quat[~bad]
    T = Ts_from_xyz_quat(pos, quat)
    if setup.floor is not None and setup.floor.T_odomchild_base is not None:
        T = T @ setup.floor.T_odomchild_base  # odometry of base_footprint: the base frame's poses
    wheels = None
    if cfg.robot.odometry.model == "diff_drive":
        wheels = _wheel_angles(log, setup, cfg, stamps)
    return WheelOdometry(stamps.astype(np.int64), T, wheels)


def _wheel_angles(
    log: Log, setup: LogSetup, cfg: CalibConfig, stamps: NDArray[np.int64]
) -> NDArray[np.float64]:
    assert setup.joint_state_topic is not None
    js = load_joint_states(log, setup.joint_state_topic)
    dd = cfg.robot.odometry.diff_drive
    cols = []
    for joint in (dd.left_joint, dd.right_joint):
        if joint not in js.names:
            raise LogError(
                f"joint {joint} not in {setup.joint_state_topic} (joints: {', '.join(js.names)}); set "
                "robot.odometry.diff_drive.left_joint / right_joint"
            )
        k = js.names.index(joint)
        ok = np.isfinite(js.position[:, k])
        t, a = js.stamps_ns[ok], js.position[ok, k]
        t, first = np.unique(t, return_index=True)
        cols.append(np.interp(stamps.astype(float), t.astype(float), a[first]))
    return np.stack(cols, axis=1)


def _sweep_period_ns(log: Log, setup: SensorSetup) -> int:
    """A LiDAR topic's sweep period, when its clouds carry no time field (0 otherwise): the median
    step of its header stamps, which lost messages do not lengthen as they would the mean."""
    stamps: list[int] = []
    for rec in log.messages(topics=[setup.topic]):
        if not isinstance(rec, PointCloud):
            continue
        if rec.point_stamps_ns is not None:
            return 0
        stamps.append(rec.stamp_ns)
    steps = np.diff(np.unique(np.asarray(stamps, np.int64)))
    return int(np.median(steps)) if len(steps) else 0


def _clouds(
    log: Log,
    topic: str,
    odom: WheelOdometry,
    stats: dict[str, int],
    shift_ns: int = 0,
    sweep_ns: int = 0,
) -> Iterator[PointCloud]:
    """The topic's clouds inside the odometry's time span (so every cloud has a base pose).

    shift_ns: added to every stamp (header and per point): the sensor's clock offset as far as it
    is known, so that the clouds are stamped on the odometry's clock. sweep_ns: a spinning LiDAR's
    sweep period; a cloud without a time field then gets times from its azimuths
    (:func:`calibtool.frontend.sweep_times.azimuth_point_times`), counted in ``stats``.
    """
    t0, t1 = int(odom.stamps_ns[0]), int(odom.stamps_ns[-1])
    for rec in log.messages(topics=[topic]):
        if not isinstance(rec, PointCloud):
            continue
        if sweep_ns and rec.point_stamps_ns is None:
            times = azimuth_point_times(rec.points_xyz, rec.stamp_ns, sweep_ns)
            if times is not None:
                rec = replace(rec, point_stamps_ns=times)
                stats["azimuth_times"] = stats.get("azimuth_times", 0) + 1
        if shift_ns:
            points_ns = None if rec.point_stamps_ns is None else rec.point_stamps_ns + shift_ns
            rec = replace(rec, stamp_ns=rec.stamp_ns + shift_ns, point_stamps_ns=points_ns)
        stats["read"] += 1
        lo, hi = _sweep_span_ns(rec)
        if lo < t0 or hi > t1 or len(rec.points_xyz) == 0:
            stats["outside"] += 1
            continue
        yield rec


def _sweep_span_ns(cloud: PointCloud) -> tuple[int, int]:
    """The times a cloud's deskew asks its sensor's trajectory for: from the earliest of its header
    stamp and point times to the latest."""
    lo = hi = int(cloud.stamp_ns)
    if cloud.point_stamps_ns is not None and len(cloud.point_stamps_ns):
        lo, hi = min(lo, int(cloud.point_stamps_ns.min())), max(hi, int(cloud.point_stamps_ns.max()))
    return lo, hi


MAX_HANDED_BYTES = 64 * 2**20
"""Points a sensor's worker has out with the helpers at most (bytes); beyond, it extracts the next
cloud itself. A helper may not be free for a while (a worker still on the depth cameras, or two
LiDARs on two workers): about 190 clouds of a 16-beam LiDAR's 14 400 points wait at most."""

Extractor = Callable[[NDArray[np.float64], str, int], list[PlaneObs]]


@dataclass
class PlaneHelpers:
    """A KISS-ICP sensor's keyframe clouds, handed from its worker to idle workers, which extract
    their planes while KISS-ICP runs (:func:`measure_sensors`).

    todo: queue of ``(slot, points (N, 3) in the sensor frame, stamp_ns)``; done: queue of
    ``(slot, planes or the exception raised)``; closed: set once no more clouds will come.
    handed: the slots out with the helpers and the bytes of their points (kept by the sensor's own
    worker).
    """

    todo: Any
    done: Any
    closed: Any
    handed: dict[int, int] = field(default_factory=dict)

    @classmethod
    def make(cls, ctx: Any) -> PlaneHelpers:
        return cls(ctx.Queue(), ctx.Queue(), ctx.Event())

    def hand(
        self,
        slots: list[list[PlaneObs] | None],
        slot: int,
        P: NDArray[np.float64],
        stamp_ns: int,
        extract: Extractor,
        sensor: str,
    ) -> None:
        """Hand the cloud of ``slot`` to a helper, or extract it here when ``MAX_HANDED_BYTES`` are
        out."""
        self._receive(slots, block=False)
        if sum(self.handed.values()) + P.nbytes > MAX_HANDED_BYTES:
            slots[slot] = extract(P, sensor, stamp_ns)
            return
        self.todo.put((slot, P, stamp_ns))
        self.handed[slot] = P.nbytes

    def collect(self, slots: list[list[PlaneObs] | None], extract: Extractor, sensor: str) -> None:
        """Close the queue and fill every slot handed out: the clouds no helper took are extracted
        here, the others' planes are waited for."""
        self.closed.set()
        while self.handed:
            try:
                slot, P, stamp = self.todo.get_nowait()
            except queue.Empty:
                self._receive(slots, block=True)
                continue
            self._fill(slots, slot, extract(P, sensor, stamp))

    def _receive(self, slots: list[list[PlaneObs] | None], block: bool) -> None:
        """The planes the helpers have sent back (waiting a little for one when ``block``)."""
        while self.handed:
            try:
                slot, found = self.done.get(timeout=0.05) if block else self.done.get_nowait()
            except queue.Empty:
                return
            self._fill(slots, slot, found)
            block = False

    def _fill(self, slots: list[list[PlaneObs] | None], slot: int, found: Any) -> None:
        if isinstance(found, BaseException):
            raise found
        slots[slot] = found
        del self.handed[slot]

    def serve(self, extract: Extractor, sensor: str) -> None:
        """Extract the clouds handed out until the queue is closed and empty."""
        while True:
            try:
                slot, P, stamp = self.todo.get(timeout=0.05)
            except queue.Empty:
                if self.closed.is_set():
                    return
                continue
            try:
                found: Any = extract(P, sensor, stamp)
            except Exception as err:  # raised again by the sensor's own worker
                found = err
            self.done.put((slot, found))


# Sensor odometry used for deskewing only when its motion over the sweep agrees with the wheels.
_DESKEW_GATE_M = 0.02
_DESKEW_GATE_RAD = np.radians(1.0)


def _agree(own: NDArray[np.float64], wheel: NDArray[np.float64]) -> bool:
    """Whether two relative sensor motions over a sweep agree in turn angle and travelled distance.

    Both are invariant to the extrinsic's rotation (and nearly to its lever arm over one sweep), so
    a poor initial guess does not make good sensor odometry look wrong.
    """

    d_dist = abs(np.linalg.norm(own[:3, 3]) - np.linalg.norm(wheel[:3, 3]))
    d_angle = abs(rotation_angle_rad(own[:3, :3]) - rotation_angle_rad(wheel[:3, :3]))
    return bool(d_dist <= _DESKEW_GATE_M and d_angle <= _DESKEW_GATE_RAD)


def _deskewed(
    cloud: PointCloud, own_at: PoseFunction | None, wheel_sensor: PoseFunction
) -> tuple[NDArray[np.float64], float | None]:
    """The cloud's points in the sensor frame at its header stamp (motion during the sweep undone),
    and the angle the sensor turned over the sweep when the wheel odometry deskewed it (None: its
    own odometry did, or there was nothing to undo).

    The sensor's own odometry is preferred (it does not depend on the extrinsic), but LiDAR odometry
    fails where the scene is degenerate (a corridor: it stops moving along the axis), so it is used
    only where its motion over this sweep agrees with the wheel odometry's prediction.
    """
    P = np.asarray(cloud.points_xyz, float)
    if cloud.point_stamps_ns is None or np.ptp(cloud.point_stamps_ns) == 0:
        return P, None
    span = np.array(_sweep_span_ns(cloud), np.int64)
    wheel = relative_motions(*wheel_sensor(span)[:, None])[0]
    if own_at is not None:
        try:
            own = relative_motions(*own_at(span)[:, None])[0]
            if _agree(own, wheel):
                return deskew_points(P, cloud.point_stamps_ns, own_at, cloud.stamp_ns), None
        except FrontendError:
            pass  # sweep outside the sensor odometry's span (first sweep): use wheel odometry
    turn = rotation_angle_rad(wheel[:3, :3])
    return deskew_points(P, cloud.point_stamps_ns, wheel_sensor, cloud.stamp_ns), float(turn)


def held_pose_params(setup: SensorSetup) -> dict[str, str]:
    """The pose parameters of ``setup``'s sensor that its data cannot determine, with the reason
    (a 2D laser's z, roll, pitch: :data:`calibtool.frontend.lines.SCAN_UNSEEN_PARAMS`); held at
    the guess."""
    return dict(SCAN_UNSEEN_PARAMS) if setup.type.value == "laser2d" else {}


def _plane_extractor(setup: SensorSetup, cfg: CalibConfig) -> Extractor:
    """``(points_xyz, sensor, stamp_ns) -> planes`` of the sensor's type: vertical planes from the
    lines of a 2D scan, planes of a 3D cloud otherwise."""
    planes = cfg.frontend.planes
    if setup.type.value == "laser2d":
        return partial(extract_lines, settings=planes.laser2d)
    return partial(extract_planes, settings=planes.for_type(setup.type.value))


def needs_sensor_odometry(setup: SensorSetup, cfg: CalibConfig) -> bool:
    """Whether the sensor's own odometry (KISS-ICP over every cloud) buys anything.

    It feeds three things: the sensor's motion factors (``solver.motion.<type>.use``), the deskew
    of a spinning LiDAR's sweeps, and the closed-form initialization of x, y and yaw. A depth
    camera has no sweep to deskew, and its motion factors are off by default (its odometry drifts
    by decimetres per second): then its KISS-ICP run, the most costly part of the front end, buys
    only an initial x, y, yaw, which the plane factors find from the guess (and, far from it, the
    solve measures again from its first solution: ``frontend.reseed``), so it is not run.
    """
    motion = getattr(cfg.solver.motion, setup.type.value)
    return bool(motion.use) or setup.type.value == "lidar"


def _steady_turning(
    odom: WheelOdometry, setup: SensorSetup, cfg: CalibConfig, time_shift_s: float
) -> SteadyMask | None:
    """Where a keyframe of ``setup``'s sensor may be: no short turn command of the wheel odometry
    within the range its clock offset is searched in (``frontend.keyframes.max_turn_rate_excess_radps``).
    The offset is read against the base's motion around each keyframe, which the wheels misreport
    there. None when the offset is not estimated."""
    to = setup.time_offset
    if not to.estimate:
        return None
    half = to.range_s + abs(to.initial_s - time_shift_s)
    return steady_turning(
        odom.heading_at,
        half,
        cfg.solver.odometry_noise.turn_rate_step_s,
        cfg.frontend.keyframes.max_turn_rate_excess_radps,
        cfg.solver.odometry_noise.turn_accel_allowance_radps2,
    )


def measure_sensor(
    log: Log,
    cfg: CalibConfig,
    setup: SensorSetup,
    odom: WheelOdometry,
    rng: np.random.Generator,
    guess: NDArray[np.float64] | None = None,
    time_shift_s: float = 0.0,
    deskew_extrinsic: NDArray[np.float64] | None = None,
    helpers: PlaneHelpers | None = None,
    deskew_odometry: OdometryCorrection | None = None,
) -> SensorMeasurements:
    """KISS-ICP, keyframes, planes and the initial extrinsic of one sensor.

    guess: the extrinsic the front end works with (wheel-odometry seeding of kiss-icp, deskew
    fallback, floor gate, initialization); default the setup's. The prior stays on the setup's.
    time_shift_s: the sensor's clock offset as known, added to its stamps before measuring.
    deskew_extrinsic: a solved extrinsic to deskew the sweeps with, through the wheel odometry,
    instead of the sensor's own odometry (``frontend.reseed.deskew_with_wheels``).
    deskew_odometry: the solved odometry bias that wheel odometry is corrected with first (None:
    the raw odometry).
    helpers: where other processes take the keyframe clouds of a KISS-ICP sensor to extract their
    planes (:func:`measure_sensors`); the same planes as extracted here.
    """
    shift_ns = round(time_shift_s * 1e9)
    sweep_ns = _sweep_period_ns(log, setup) if setup.type.value == "lidar" else 0
    fe = cfg.frontend
    base_at = odom.pose_function()
    steady = _steady_turning(odom, setup, cfg, time_shift_s)
    X0 = setup.T_base_sensor_init if guess is None else np.asarray(guess, float)
    stats = {"read": 0, "outside": 0}
    stamps: list[int] = []

    def tee() -> Iterator[PointCloud]:
        for c in _clouds(log, setup.topic, odom, stats, shift_ns, sweep_ns):
            stamps.append(c.stamp_ns)
            yield c

    notes: list[str] = []
    traj: SensorTrajectory | None = None
    slots: list[list[PlaneObs] | None] = []  # per keyframe taken, its planes (None: with a helper)
    map_points: dict[int, NDArray[np.float32]] = {}
    guess_turns: list[float] = []  # per keyframe sweep deskewed by the wheels through X0: its turn, rad
    wheel_sensor = sensor_pose_function(base_at, X0)
    wheel_deskew = None
    if deskew_extrinsic is not None:
        deskew_base_at = (
            base_at if deskew_odometry is None else odom.corrected(deskew_odometry).pose_function()
        )
        wheel_deskew = sensor_pose_function(deskew_base_at, deskew_extrinsic)
    extract = _plane_extractor(setup, cfg)
    handing = helpers

    def take(cloud: PointCloud, own_at: PoseFunction | None) -> None:
        """Planes and map points of a keyframe's cloud."""
        if wheel_deskew is None:
            P, turn = _deskewed(cloud, own_at if fe.sweep_deskew == "auto" else None, wheel_sensor)
            if turn is not None:  # through the guess
                guess_turns.append(turn)
        else:
            P, _ = _deskewed(cloud, None, wheel_deskew)
        slots.append(None)
        if handing is None:
            slots[-1] = extract(P, setup.name, cloud.stamp_ns)
        else:
            handing.hand(slots, len(slots) - 1, P, cloud.stamp_ns, extract, setup.name)
        pick = rng.choice(len(P), size=min(MAP_POINTS_PER_KEYFRAME, len(P)), replace=False)
        map_points[cloud.stamp_ns] = P[np.sort(pick)].astype(np.float32)

    def restart() -> None:
        """Forget the keyframes taken so far (those with a helper finished first)."""
        if handing is not None:
            handing.collect(slots, extract, setup.name)
        slots.clear()
        map_points.clear()
        guess_turns.clear()

    # keyframes chosen as the clouds come (the log is read once); out of order, among the sorted
    # stamps below. Without KISS-ICP each is taken at once; with it, once a pose later than its sweep
    # is registered: the trajectory's interpolation over the sweep is then the whole one's
    stream = KeyframeStream(base_at, fe.keyframes, steady)
    pending: deque[PointCloud] = deque()
    in_order = True

    def tee_keys() -> Iterator[PointCloud]:
        nonlocal in_order
        for c in tee():
            if len(stamps) > 1 and c.stamp_ns <= stamps[-2]:
                in_order = False  # header stamps out of order (kiss-icp refuses them)
            elif in_order and stream.accept(c.stamp_ns):
                pending.append(c)
            yield c

    if not needs_sensor_odometry(setup, cfg):
        for _ in tee_keys():
            while pending:
                take(pending.popleft(), None)
    else:

        def on_pose(pose_stamps: list[int], kiss_poses: list[NDArray[np.float64]]) -> None:
            if not in_order:
                return
            while pending and _sweep_span_ns(pending[0])[1] < pose_stamps[-1]:
                cloud = pending.popleft()
                # the poses from the last one at or before the sweep's start: the same bracketing
                # poses as the whole trajectory's, in time independent of the log's length
                first = max(bisect.bisect_right(pose_stamps, _sweep_span_ns(cloud)[0]) - 1, 0)
                own = pose_interpolator(
                    pose_stamps[first:], poses_from_first(kiss_poses, first), f"{setup.type.value} odometry"
                )
                take(cloud, own)

        try:
            traj = run_sensor_odometry(
                tee_keys(), setup.type.value, fe, wheel_motion_predictor(base_at, X0), on_pose
            )
        except FrontendError as err:
            notes.append(f"{setup.name}: no sensor odometry ({err})")
        if traj is not None and in_order:
            own_at = traj.pose_function()
            while pending:  # sweeps past the last pose: the whole trajectory, as for any other
                take(pending.popleft(), own_at)
        else:
            pending.clear()
            restart()
    if not stamps:
        raise LogError(
            f"sensor {setup.name}: no valid cloud on {setup.topic} inside the odometry's time span "
            f"({stats['read']} read, {stats['outside']} outside it or empty); check the topic and the clocks"
        )
    cloud_stamps = np.unique(np.asarray(stamps, np.int64))
    keys = cloud_stamps[select_keyframes(cloud_stamps, base_at, fe.keyframes, steady)]
    if len(map_points) != len(keys) or not np.array_equal(np.fromiter(map_points, np.int64), keys):
        # stamps out of order, or no sensor odometry: the keyframes from the sorted stamps, read again
        restart()
        handing = None
        key_set = set(int(k) for k in keys)
        whole = traj.pose_function() if traj is not None else None
        for cloud in _clouds(log, setup.topic, odom, {"read": 0, "outside": 0}, shift_ns, sweep_ns):
            if cloud.stamp_ns in key_set:
                key_set.discard(cloud.stamp_ns)
                take(cloud, whole)
    if handing is not None:
        handing.collect(slots, extract, setup.name)
    planes = [p for found in slots for p in (found or [])]
    init = _initialize(setup, X0, traj, planes, odom, cfg, notes)
    reseeded = None
    if guess is not None:
        reseeded = X0
        dt, dr = pose_error(X0, setup.T_base_sensor_init)
        notes.append(
            f"{setup.name}: solved {1e3 * dt:.0f} mm / {np.degrees(dr):.1f} deg from the log's guess; "
            "measured again from the solution (frontend.reseed)"
        )
    if stats.get("azimuth_times"):
        notes.append(
            f"{setup.name}: clouds without a per-point time field; times taken from each point's azimuth "
            f"over a {1e3 * sweep_ns / 1e9:.0f} ms sweep starting at the header stamp "
            f"({stats['azimuth_times']} of {stats['read']} clouds)"
        )
    if deskew_extrinsic is not None and setup.type.value == "lidar":
        notes.append(
            f"{setup.name}: sweeps deskewed with the wheel odometry through the solved extrinsic "
            "(frontend.reseed.deskew_with_wheels)"
        )
    if shift_ns:
        notes.append(
            f"{setup.name}: clock offset {1e3 * time_shift_s:+.1f} ms found; its clouds were measured again "
            "on the odometry's clock (frontend.reseed.time_offset_s)"
        )
    return SensorMeasurements(
        setup,
        traj,
        keys,
        planes,
        init,
        map_points,
        len(cloud_stamps),
        notes,
        reseeded,
        stats["outside"],
        time_shift_s,
        guess_deskew_turns_rad=np.asarray(guess_turns, float),
    )


SensorDone = Callable[[int, str], None]
"""(sensors done, sensor name) after each sensor is measured."""

_FORKED: list[tuple[Any, ...]] = []
"""What :func:`measure_sensors` hands its forked workers (inherited, never pickled: the wheel
odometry holds its interpolator)."""


def measure_sensors(
    log: Log,
    path: Path,
    cfg: CalibConfig,
    setup: LogSetup,
    odom: WheelOdometry,
    seed: Sequence[int],
    guesses: Mapping[str, NDArray[np.float64]],
    time_shifts_s: Mapping[str, float],
    jobs: int = 1,
    done: SensorDone | None = None,
    deskew_extrinsics: Mapping[str, NDArray[np.float64]] | None = None,
    known: Mapping[str, SensorMeasurements] | None = None,
    deskew_odometry: OdometryCorrection | None = None,
) -> dict[str, SensorMeasurements]:
    """:func:`measure_sensor` for every sensor of ``setup`` (keys in its order), ``jobs`` at once.

    known: sensors already measured with these inputs (from the front-end cache), taken as they are.

    With ``jobs > 1`` (and where processes can fork) each sensor is measured in a forked process
    reading its own handle on ``path``: KISS-ICP is one sensor's work at a time, so two cores
    measure a LiDAR and two depth cameras in about the LiDAR's time. Sensors that run KISS-ICP
    (:func:`needs_sensor_odometry`) start first; each hands its keyframe clouds to a helper task
    (:class:`PlaneHelpers`) queued after the sensors, so that a worker done with its sensors
    extracts the planes while KISS-ICP goes on (what no helper took, the sensor's worker extracts
    itself once KISS-ICP is done). Every sensor draws from its own generator
    (``seed`` + its index), and the losses a worker's reader meets come back in
    :attr:`SensorMeasurements.losses` (:func:`log_losses` merges them), so the result does not
    depend on ``jobs``.
    """
    sensors = list(setup.sensors)
    deskew = dict(deskew_extrinsics or {})
    rngs = [np.random.default_rng([*seed, j]) for j in range(len(sensors))]
    known = dict(known or {})
    out: dict[int, SensorMeasurements] = {j: known[s.name] for j, s in enumerate(sensors) if s.name in known}
    todo = [j for j in range(len(sensors)) if j not in out]
    if out and done is not None:
        done(len(out), ", ".join(sensors[j].name for j in sorted(out)))
    # a KISS-ICP sensor keeps a second worker busy with its planes, even alone
    jobs = min(jobs, len(todo) + sum(needs_sensor_odometry(sensors[j], cfg) for j in todo))
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        for j in todo:
            s = sensors[j]
            guess, shift = guesses.get(s.name), time_shifts_s.get(s.name, 0.0)
            out[j] = measure_sensor(
                log, cfg, s, odom, rngs[j], guess, shift, deskew.get(s.name), deskew_odometry=deskew_odometry
            )
            if done is not None:
                done(len(out), s.name)
        return {s.name: out[j] for j, s in enumerate(sensors)}
    order = sorted(todo, key=lambda j: not needs_sensor_odometry(sensors[j], cfg))
    ctx = multiprocessing.get_context("fork")
    helpers = {j: PlaneHelpers.make(ctx) for j in order if needs_sensor_odometry(sensors[j], cfg)}
    # the sensors first (KISS-ICP's first), then a helper per KISS-ICP sensor for the idle workers
    tasks = [(j, False) for j in order] + [(j, True) for j in helpers]
    _FORKED[:] = [(path, cfg, sensors, odom, rngs, guesses, time_shifts_s, deskew, helpers, deskew_odometry)]
    try:
        with ctx.Pool(jobs) as pool:
            for j, m in pool.imap_unordered(_measure_forked, tasks):
                if m is None:  # a helper's task
                    continue
                out[j] = m
                if done is not None:
                    done(len(out), sensors[j].name)
    finally:
        _FORKED.clear()
    return {s.name: out[j] for j, s in enumerate(sensors)}


def _measure_forked(task: tuple[int, bool]) -> tuple[int, SensorMeasurements | None]:
    path, cfg, sensors, odom, rngs, guesses, shifts, deskew, helpers, deskew_odometry = _FORKED[0]
    j, helping = task
    s = sensors[j]
    if helping:
        helpers[j].serve(_plane_extractor(s, cfg), s.name)
        return j, None
    with open_log([path]) as log:
        m = measure_sensor(
            log,
            cfg,
            s,
            odom,
            rngs[j],
            guesses.get(s.name),
            shifts.get(s.name, 0.0),
            deskew.get(s.name),
            helpers.get(j),
            deskew_odometry,
        )
        m.losses = list(log.losses)
    return j, m


def log_losses(log: Log, measured: Mapping[str, SensorMeasurements]) -> list[Loss]:
    """The log's losses and those its sensors' own readers met, each once, in the order met."""
    out: list[Loss] = []
    for loss in [*log.losses, *(x for m in measured.values() for x in m.losses)]:
        if loss not in out:
            out.append(loss)
    return out


def _initialize(
    setup: SensorSetup,
    X0: NDArray[np.float64],
    traj: SensorTrajectory | None,
    planes: list[PlaneObs],
    odom: WheelOdometry,
    cfg: CalibConfig,
    notes: list[str],
) -> HandEyeInit | None:
    """Planar-aware closed-form initial extrinsic from sensor vs wheel motion and the floor."""
    fe = cfg.frontend
    floor = find_floor_in_sensor(planes, X0, fe.floor)
    if traj is None or len(traj) < 3:
        if floor is None:
            notes.append(f"{setup.name}: no sensor odometry and no floor: starting from the log's guess")
            return None
        stamps, T_first = np.zeros(0, np.int64), np.zeros((0, 4, 4))
    else:
        ok = odom.contains(traj.stamps_ns)
        stamps, T_first = traj.stamps_ns[ok], traj.T_first_sensor[ok]
    Tb = odom.pose_function()(stamps) if len(stamps) else np.zeros((0, 4, 4))
    pairs = make_motion_pairs(stamps, Tb, T_first, fe.handeye.pair_baseline_s, fe.handeye.pair_stride_s)
    try:
        return init_extrinsic(pairs, fe.handeye, floor, fe.floor.z_m, X0)
    except FrontendError as err:
        notes.append(f"{setup.name}: initialization failed ({err}); starting from the log's guess")
        return None


def planar_increments(odom: WheelOdometry, t0: int, t1: int) -> NDArray[np.float64]:
    """(K, 3) ``[d_forward_m, d_lateral_m, d_theta_rad]`` SE(2) logs of the odometry sub-steps in [t0, t1]."""
    inner = odom.stamps_ns[(odom.stamps_ns > t0) & (odom.stamps_ns < t1)]
    t = np.concatenate([[t0], inner, [t1]]).astype(np.int64)
    T = odom.pose_function()(t)
    rel = relative_motions(T[:-1], T[1:])
    dx, dy = rel[:, 0, 3], rel[:, 1, 3]
    th = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
    small = np.abs(th) < 1e-9
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.0, (1.0 - np.cos(safe)) / safe)
    det = a * a + b * b
    fwd = (a * dx + b * dy) / det
    lat = (-b * dx + a * dy) / det
    return np.stack([fwd, lat, th], axis=1)


def wheel_increments(odom: WheelOdometry, t0: int, t1: int) -> NDArray[np.float64]:
    """(K, 2) ``[dphi_left_rad, dphi_right_rad]`` wheel angle increments of the sub-steps in [t0, t1]."""
    assert odom.wheel_angles_rad is not None
    inner = odom.stamps_ns[(odom.stamps_ns > t0) & (odom.stamps_ns < t1)]
    t = np.concatenate([[t0], inner, [t1]]).astype(float)
    ts = odom.stamps_ns.astype(float)
    ang = np.stack([np.interp(t, ts, odom.wheel_angles_rad[:, k]) for k in range(2)], axis=1)
    return np.diff(ang, axis=0)
