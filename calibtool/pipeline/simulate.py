"""Use case ``simulate``: a synthetic ROS log with ground truth, from a world, a robot and a motion.

``simulate(world="room", robot="jeeves", motion="room_fig8", out=Path("runs/fig8"), fmt="mcap",
seed=1)`` writes the log ``runs/fig8`` (a rosbag2 directory; ``runs/fig8.bag`` for ``fmt="bag"``),
``runs/fig8.truth.yaml`` (docs/formats.md) and ``runs/fig8.trajectory.tum``. Nothing is printed;
progress goes to an optional callback.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import calibtool
from calibtool.errors import OutputError, SimulationError
from calibtool.geometry import xyz_rpy_from_T
from calibtool.io.writer import LOG_FORMATS, Compression, LogFormat, LogWriter
from calibtool.planning.plan_file import is_plan_mapping, plan_from_mapping
from calibtool.sim.engine import ProgressFn, SimulationSetup, prepare, write_messages
from calibtool.sim.loading import (
    deep_merge,
    load_motion,
    load_robot,
    load_scenario,
    load_world,
    read_yaml,
    resolve,
)
from calibtool.sim.odometry import WheelGeometry
from calibtool.sim.specs import MotionSpec, RobotSpec, ScenarioSpec, StartPose, WorldSpec
from calibtool.sim.truth import build_truth, dump_truth, truth_paths, tum_text

#: zstd level of simulated mcap chunks unless asked otherwise: the simulator is compression-bound
FAST_MCAP_LEVEL = 1
#: robot override of ``odom_tf_only``: the wheel odometry on /tf instead of a nav_msgs/Odometry topic
ODOM_TF_ONLY_OVERRIDES: dict[str, Any] = {"drive": {"publish_odometry": False, "publish_tf": True}}


@dataclass(frozen=True)
class SimulationSummary:
    """What a simulation wrote and how long it took.

    message_counts: messages per topic; points_per_sensor: returns written per sensor;
    size_bytes: size of the log (all files of a rosbag2 directory); wall_time_s: run time;
    cpu_time_s: CPU time of this process over the run (all threads).
    """

    log_path: Path
    truth_path: Path
    trajectory_path: Path
    fmt: str
    seed: int
    duration_s: float
    message_counts: dict[str, int]
    points_per_sensor: dict[str, int]
    size_bytes: int
    wall_time_s: float
    cpu_time_s: float = 0.0
    scenario: str | None = None

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


def log_size_bytes(path: Path) -> int:
    """Bytes of a log file, or of every file in a rosbag2 directory."""
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def default_log_path(out: Path, fmt: str) -> Path:
    """``out`` as a log path of the format: ``.bag`` added for ROS 1 when missing."""
    if fmt == "bag" and out.suffix != ".bag":
        return out.with_name(out.name + ".bag")
    return out


def _ref_name(ref: object) -> str:
    if isinstance(ref, WorldSpec | RobotSpec | MotionSpec):
        return ref.name or type(ref).__name__
    if isinstance(ref, dict):
        return str(ref.get("name", "<mapping>"))
    return str(ref)


def _scenario_record(
    setup: SimulationSetup,
    *,
    refs: dict[str, str],
    scenario_name: str | None,
    fmt: str,
    duration_s: float | None,
    truth_rate_hz: float,
) -> dict[str, Any]:
    t_wo, rpy_wo = xyz_rpy_from_T(setup.T_world_odom)
    faults = {"faults": setup.faults.record(setup.start_time_ns)} if setup.faults else {}
    return {
        "name": scenario_name,
        "world": refs["world"],
        "robot": refs["robot"],
        "motion": refs["motion"],
        "duration_s": setup.duration_ns / 1e9,
        "requested_duration_s": duration_s,
        "format": fmt,
        "start_time_ns": int(setup.start_time_ns),
        "truth_rate_hz": float(truth_rate_hz),
        "odom_in_world": {
            "translation_m": [float(x) for x in t_wo],
            "rotation_rpy_rad": [float(x) for x in rpy_wo],
        },
        "floor_z_in_base_m": 0.0 - float(setup.robot.base_link_height_m),
        **faults,
        "calibtool_version": calibtool.__version__,
        "effective": {
            "world": setup.world.spec.model_dump(mode="json"),
            "robot": setup.robot.model_dump(mode="json"),
            "motion": setup.motion.model_dump(mode="json"),
        },
    }


def parse_start_pose(text: str) -> StartPose:
    """``"X,Y,YAW"`` (world frame; m, m, rad) as a StartPose; SimulationError if malformed."""
    parts = [p.strip() for p in text.split(",")]
    try:
        x, y, yaw = (float(p) for p in parts)
    except ValueError:
        raise SimulationError(
            f"start pose must be X,Y,YAW (metres, metres, radians; e.g. 0.5,-1.0,1.57), got {text!r}"
        ) from None
    if not all(np.isfinite([x, y, yaw])):
        raise SimulationError(f"start pose must be finite numbers X,Y,YAW, got {text!r}")
    return StartPose(xy_m=(x, y), yaw_rad=yaw)


def load_motion_or_plan(
    ref: str | Path | MotionSpec | dict[str, Any], base_dir: Path | None = None
) -> MotionSpec:
    """A motion program by name, path, mapping or model, or the drive of a PLAN.yaml.

    A mapping with ``schema_version`` and ``primitives``/``schedule`` is a plan file
    (calibtool.planning.plan_file): its ``primitives`` are driven under its ``limits`` (they are
    the authority; the plan's schedule is the same motion). A ``converged`` or ``no_gain`` plan
    drives nothing: ConfigError.
    """
    if isinstance(ref, str | Path):
        path = resolve("motion", ref, base_dir)
        data = read_yaml(path, "motion")
        if is_plan_mapping(data):
            return plan_from_mapping(data, str(path)).motion_spec(path.stem)
        return load_motion(path)
    if is_plan_mapping(ref):
        return plan_from_mapping(ref).motion_spec("plan")
    return load_motion(ref, base_dir)


def _write_text_tmp(path: Path, text: str) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.fchmod(fd, 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    return Path(name)


def simulate(
    world: str | Path | WorldSpec | dict[str, Any],
    robot: str | Path | RobotSpec | dict[str, Any],
    motion: str | Path | MotionSpec | dict[str, Any],
    out: Path | str,
    fmt: LogFormat = "mcap",
    seed: int = 0,
    force: bool = False,
    progress: ProgressFn | None = None,
    *,
    duration_s: float | None = None,
    start_pose: StartPose | None = None,
    robot_overrides: dict[str, Any] | None = None,
    world_overrides: dict[str, Any] | None = None,
    truth_rate_hz: float = 100.0,
    check_collisions: bool = True,
    scenario_name: str | None = None,
    base_dir: Path | None = None,
    compression: Compression = "default",
    compression_level: int | None = None,
    odom_tf_only: bool = False,
) -> SimulationSummary:
    """Simulate a recording and write the log plus its ground truth.

    Args:
        world, robot, motion: a built-in name (configs/sim/<kind>s/<name>.yaml), a YAML path, a
            mapping or a model; ``motion`` may also be a PLAN.yaml (:func:`load_motion_or_plan`).
            ``robot_overrides`` and ``world_overrides`` are deep-merged into
            the robot and the world before validation (e.g. sensor rates, walking people).
        out: the log path (rosbag2 directory for mcap/db3; ``.bag`` is appended for bag if missing).
        fmt: ``"mcap"`` (zstd chunks), ``"db3"`` (per-message zstd) or ``"bag"`` (ROS 1, lz4).
        seed: seeds every random draw (noise, dropout, nominal-extrinsic error); same seed, same bytes.
        force: replace an existing log and truth files.
        progress: called with the fraction done in [0, 1].
        duration_s: recording length (None = the motion plus 0.5 s at rest).
        start_pose: base_link pose in the world at t = 0 (None = the world's ``start_pose``).
        truth_rate_hz: rate of the TUM ground-truth trajectory.
        check_collisions: refuse motions that drive the footprint into an obstacle.
        compression: as :class:`~calibtool.io.writer.LogWriter` (``"default"``: zstd for mcap/db3,
            lz4 for bag; ``"bz2"`` makes ROS 1 bags about half the size of lz4 ones, slower).
        compression_level: zstd level of mcap chunks; None = ``FAST_MCAP_LEVEL`` (1: about 15 % less CPU
            than rosbags' level 3 for 13 % larger files); 19 for the small committed samples.
        odom_tf_only: publish the wheel odometry as odom -> base_link (base_footprint when the
            robot has one) on /tf only, without the nav_msgs/Odometry topic (applied over
            ``robot_overrides``).

    Raises:
        SimulationError: invalid world/robot/motion or a colliding motion.
        ConfigError: an invalid plan file, or one that drives nothing (converged, no_gain).
        OutputError: the output exists (without ``force``) or cannot be written.
    """
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    if fmt not in LOG_FORMATS:
        raise SimulationError(f"format must be one of {', '.join(LOG_FORMATS)}, got {fmt!r}")
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise SimulationError(f"seed must be a non-negative integer, got {seed!r}")
    w = load_world(world, base_dir, world_overrides)
    if odom_tf_only:
        robot_overrides = deep_merge(robot_overrides or {}, ODOM_TF_ONLY_OVERRIDES)
    r = load_robot(robot, robot_overrides, base_dir)
    m = load_motion_or_plan(motion, base_dir)
    log_path = default_log_path(Path(out), fmt)
    truth_path, tum_path = truth_paths(log_path)
    # check every target before the work
    if compression_level is None and fmt == "mcap" and compression in ("default", "zstd"):
        compression_level = FAST_MCAP_LEVEL
    writer = LogWriter(log_path, fmt, compression, overwrite=force, compression_level=compression_level)
    for p in (truth_path, tum_path):
        if p.exists() and not force:
            raise OutputError(f"{p} exists already; pass force (--force) to replace it")

    setup = prepare(
        w,
        r,
        m,
        seed=int(seed),
        duration_s=duration_s,
        start_pose=start_pose,
        check_collisions=check_collisions,
    )
    refs = {"world": _ref_name(world), "robot": _ref_name(robot), "motion": _ref_name(motion)}
    scen = _scenario_record(
        setup,
        refs=refs,
        scenario_name=scenario_name,
        fmt=fmt,
        duration_s=duration_s,
        truth_rate_hz=truth_rate_hz,
    )
    doc = build_truth(
        base_frame=r.base_frame,
        true_extrinsics={n: (e.frame_id, e.T_base_frame_true) for n, e in setup.extrinsics.items()},
        nominal_extrinsics={n: (e.frame_id, e.T_base_frame_nominal) for n, e in setup.extrinsics.items()},
        true_geometry=WheelGeometry.true(r.drive),
        nominal_geometry=WheelGeometry.nominal(r.drive),
        trajectory_tum=tum_path.name,
        scenario=scen,
        seed=int(seed),
        time_offsets_s={n: 0.0 - float(sim.spec.stamp_error_s) for n, sim in setup.sensors.items()},
    )
    period_ns = round(1e9 / truth_rate_hz)
    t_rel = np.arange(0, setup.duration_ns + 1, period_ns, dtype=np.int64)
    xyy = setup.trajectory.sample(t_rel)
    tum = tum_text(
        setup.start_time_ns + t_rel, np.column_stack([xyy[:, :2], np.zeros(len(t_rel))]), xyy[:, 2]
    )

    tmp_files: list[Path] = []
    try:
        tmp_truth = _write_text_tmp(truth_path, dump_truth(doc))
        tmp_files.append(tmp_truth)
        tmp_tum = _write_text_tmp(tum_path, tum)
        tmp_files.append(tmp_tum)
        with writer:
            points = write_messages(setup, writer, progress)
        tmp_tum.replace(tum_path)
        tmp_truth.replace(truth_path)
    except OSError as err:
        raise OutputError(f"cannot write simulation output {log_path}: {err}") from err
    finally:
        for p in tmp_files:
            p.unlink(missing_ok=True)
    return SimulationSummary(
        log_path=log_path,
        truth_path=truth_path,
        trajectory_path=tum_path,
        fmt=fmt,
        seed=int(seed),
        duration_s=setup.duration_ns / 1e9,
        message_counts=dict(writer.message_counts),
        points_per_sensor=points,
        size_bytes=log_size_bytes(log_path),
        wall_time_s=time.perf_counter() - t_start,
        cpu_time_s=time.process_time() - cpu_start,
        scenario=scenario_name,
    )


def simulate_scenario(
    scenario: str | Path | ScenarioSpec | dict[str, Any],
    out: Path | str,
    fmt: LogFormat | None = None,
    force: bool = False,
    progress: ProgressFn | None = None,
    *,
    odom_tf_only: bool = False,
) -> SimulationSummary:
    """Run a scenario file (configs/sim/scenarios/*.yaml or a path) into ``out``.

    ``fmt`` None = the scenario's first format; ``odom_tf_only`` as :func:`simulate`.
    """
    spec, base_dir = load_scenario(scenario)
    fmt = fmt or spec.formats[0]
    return simulate(
        spec.world,
        spec.robot,
        spec.motion,
        out,
        fmt=fmt,
        seed=spec.seed,
        force=force,
        progress=progress,
        duration_s=spec.duration_s,
        start_pose=spec.start_pose,
        robot_overrides=spec.robot_overrides or None,
        world_overrides=spec.world_overrides or None,
        truth_rate_hz=spec.truth_rate_hz,
        check_collisions=spec.check_collisions,
        scenario_name=spec.name,
        base_dir=base_dir,
        compression=spec.bag_compression if fmt == "bag" else "default",
        compression_level=spec.compression_level if fmt == "mcap" else None,
        odom_tf_only=odom_tf_only,
    )
