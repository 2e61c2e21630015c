"""The front end of one log: which sensors run KISS-ICP, and sensors measured in forked processes."""

import multiprocessing
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calibtool.config import config_from_dict
from calibtool.errors import ConfigError
from calibtool.io import Loss, LostTopic, open_log
from calibtool.pipeline.discover import discover
from calibtool.pipeline.measure import (
    PlaneHelpers,
    SensorMeasurements,
    load_wheel_odometry,
    log_losses,
    measure_sensor,
    needs_sensor_odometry,
)
from calibtool.pipeline.solve import measure_logs, with_floor

ROOT = Path(__file__).resolve().parents[2]
FIG8 = ROOT / "sample_logs" / "jeeves_room_fig8"


def _front_end(cfg_dict: dict):  # type: ignore[no-untyped-def]
    cfg = config_from_dict(cfg_dict)
    log = open_log([FIG8])
    setup = discover(log, cfg)
    return log, with_floor(cfg, setup), setup, load_wheel_odometry(log, setup, cfg)


def test_kiss_icp_runs_for_lidars_and_for_depth_cameras_only_with_their_motion_factors():
    _, cfg, setup, _ = _front_end({})
    kinds = {s.name: needs_sensor_odometry(s, cfg) for s in setup.sensors}
    assert kinds == {"re05": True, "kinect": False, "xtion": False}
    _, cfg, setup, _ = _front_end({"solver": {"motion": {"rgbd": {"use": True}}}})
    assert all(needs_sensor_odometry(s, cfg) for s in setup.sensors)


def _measured(name: str, cfg_dict: dict, stream_keys: bool = True) -> tuple[SensorMeasurements, int]:
    """Sensor ``name`` measured with ``cfg_dict``, and how often its topic was read; with
    ``stream_keys=False`` no keyframe is taken as the clouds come."""
    import calibtool.pipeline.measure as measure

    log, cfg, setup, odom = _front_end(cfg_dict)
    sensor = next(s for s in setup.sensors if s.name == name)
    reads = []
    messages = log.messages

    def counted(topics=None, **kw):  # type: ignore[no-untyped-def]
        reads.append(topics)
        return messages(topics=topics, **kw)

    log.messages = counted  # type: ignore[method-assign]
    with pytest.MonkeyPatch.context() as mp:
        if not stream_keys:
            mp.setattr(measure, "KeyframeStream", lambda *a: SimpleNamespace(accept=lambda t: False))
        with log:
            m = measure_sensor(log, cfg, sensor, odom, np.random.default_rng(0))
    return m, reads.count([sensor.topic])


def _kinect(motion: bool) -> tuple[SensorMeasurements, int]:
    """The kinect measured with its motion factors on or off, and how often its topic was read."""
    return _measured("kinect", {"solver": {"motion": {"rgbd": {"use": motion}}}})


def test_a_depth_camera_is_measured_without_kiss_icp_unless_its_motion_counts_in_one_read_either_way():
    (off, reads_off), (on, reads_on) = _kinect(False), _kinect(True)
    assert off.trajectory is None and on.trajectory is not None
    assert (reads_off, reads_on) == (1, 1)  # with KISS-ICP, its keyframes are taken as it runs
    assert off.n_clouds > 100 and 20 < len(off.keyframe_stamps_ns) < off.n_clouds
    assert off.planes and set(off.map_points) == {int(t) for t in off.keyframe_stamps_ns}
    assert off.init is not None  # the floor still gives z, roll and pitch
    # keyframes chosen as the clouds come are those chosen among all stamps; no deskew for a camera
    assert np.array_equal(off.keyframe_stamps_ns, on.keyframe_stamps_ns)
    assert [p.coeffs.tolist() for p in off.planes] == [p.coeffs.tolist() for p in on.planes]
    assert all(np.array_equal(off.map_points[t], on.map_points[t]) for t in off.map_points)


def _same(a: SensorMeasurements, b: SensorMeasurements) -> None:
    assert np.array_equal(a.keyframe_stamps_ns, b.keyframe_stamps_ns)
    # equal up to rounding: open3d's and kiss-icp's threads may sum in another order
    assert [p.stamp_ns for p in a.planes] == [p.stamp_ns for p in b.planes]
    assert np.allclose([p.coeffs for p in a.planes], [p.coeffs for p in b.planes], atol=1e-9)
    assert a.map_points.keys() == b.map_points.keys()
    assert all(np.allclose(a.map_points[t], b.map_points[t], atol=1e-5) for t in a.map_points)
    assert (a.trajectory is None) == (b.trajectory is None)
    if a.trajectory is not None and b.trajectory is not None:
        assert np.allclose(a.trajectory.T_first_sensor, b.trajectory.T_first_sensor, atol=1e-9)
    assert np.allclose(a.T_base_sensor_start, b.T_base_sensor_start, atol=1e-9)


def test_sensors_measured_in_processes_give_what_one_process_gives():
    cfg = config_from_dict({})
    (one,) = measure_logs([FIG8], cfg, jobs=1)
    (two,) = measure_logs([FIG8], cfg, jobs=2)
    assert list(two.sensors) == list(one.sensors)  # the setup's order
    assert sorted(one.sensors) == ["kinect", "re05", "xtion"]
    for name in one.sensors:
        _same(one.sensors[name], two.sensors[name])


def test_a_log_cut_short_is_noted_once_when_its_sensors_are_read_in_processes(tmp_path):
    src = FIG8 / "jeeves_room_fig8.mcap"
    log = tmp_path / "fig8_cut"
    log.mkdir()
    data = src.read_bytes()
    (log / src.name).write_bytes(data[: int(0.75 * len(data))])
    (log / "metadata.yaml").write_text((FIG8 / "metadata.yaml").read_text())
    cfg = config_from_dict({})
    (two,) = measure_logs([log], cfg, jobs=2)
    assert len([n for n in two.loss_notes if "cut short" in n]) == 1, two.loss_notes
    assert all(not s.losses or s.losses == two.sensors["re05"].losses for s in two.sensors.values())


def test_losses_met_by_several_readers_are_listed_once_in_order():
    a = Loss("x.mcap", 10, 5, "CRC mismatch", (LostTopic("/a", 2),), 1, 2, True)
    b = Loss("x.mcap", 99, 1, "file ends inside a chunk", (), 3, None, False, True)

    log = SimpleNamespace(losses=[a])
    m = [SensorMeasurements(None, None, np.zeros(0, np.int64), [], None, losses=x) for x in ([a, b], [b])]  # type: ignore[arg-type]
    assert log_losses(log, {"s1": m[0], "s2": m[1]}) == [a, b]  # type: ignore[arg-type]


def test_a_depth_camera_whose_stamps_go_back_is_measured_on_its_sorted_stamps(monkeypatch):
    import calibtool.pipeline.measure as measure

    clouds = measure._clouds

    def swapped(*args, **kw):  # type: ignore[no-untyped-def]
        it = clouds(*args, **kw)
        first = [next(it) for _ in range(40)]
        first[20], first[21] = first[21], first[20]  # two headers out of order
        yield from first
        yield from it

    straight, _ = _kinect(False)
    monkeypatch.setattr(measure, "_clouds", swapped)
    back, reads = _kinect(False)
    assert reads == 2  # read again, keyframes chosen among the sorted stamps
    assert np.array_equal(back.keyframe_stamps_ns, straight.keyframe_stamps_ns)
    assert sorted(p.stamp_ns for p in back.planes) == sorted(p.stamp_ns for p in straight.planes)


def test_a_lidar_measured_again_deskews_its_sweeps_with_the_wheels_through_the_solved_extrinsic(monkeypatch):
    import calibtool.pipeline.measure as measure

    log, cfg, setup, odom = _front_end({})
    re05 = next(s for s in setup.sensors if s.name == "re05")
    solved = re05.T_base_sensor_init.copy()
    solved[:3, 3] += [0.01, -0.02, 0.005]
    calls: list[tuple[object, object]] = []
    deskewed = measure._deskewed

    def spy(cloud, own_at, wheel):  # type: ignore[no-untyped-def]
        calls.append((own_at, wheel))
        return deskewed(cloud, own_at, wheel)

    seen: list[np.ndarray] = []
    pose_function = measure.sensor_pose_function

    def spy_pose(base_at, T):  # type: ignore[no-untyped-def]
        seen.append(np.asarray(T, float))
        return pose_function(base_at, T)

    monkeypatch.setattr(measure, "_deskewed", spy)
    monkeypatch.setattr(measure, "sensor_pose_function", spy_pose)
    with log:
        m = measure_sensor(log, cfg, re05, odom, np.random.default_rng(0), deskew_extrinsic=solved)
    assert calls and all(own_at is None for own_at, _ in calls)  # never the LiDAR's own odometry
    assert any(np.array_equal(T, solved) for T in seen)
    assert any("deskewed with the wheel odometry through the solved extrinsic" in n for n in m.notes)
    calls.clear()
    log, cfg, setup, odom = _front_end({})
    with log:
        first = measure_sensor(log, cfg, re05, odom, np.random.default_rng(0))
    assert any(own_at is not None for own_at, _ in calls)  # a first measurement uses its own odometry
    assert not any("deskewed with the wheel odometry" in n for n in first.notes)


def test_sweeps_the_wheels_deskew_through_the_guess_keep_their_turn(monkeypatch):
    import calibtool.pipeline.measure as measure

    log, cfg, setup, odom = _front_end({})
    re05 = next(s for s in setup.sensors if s.name == "re05")
    with log:
        first = measure_sensor(log, cfg, re05, odom, np.random.default_rng(0))
    # the figure-eight sample: the LiDAR's own odometry agrees with the wheels on most sweeps
    assert 0 < len(first.guess_deskew_turns_rad) < len(first.keyframe_stamps_ns) / 4
    monkeypatch.setattr(measure, "_agree", lambda own, wheel: False)
    log, cfg, setup, odom = _front_end({})
    with log:
        wheels = measure_sensor(log, cfg, re05, odom, np.random.default_rng(0))
    turns = wheels.guess_deskew_turns_rad
    assert len(turns) == len(wheels.keyframe_stamps_ns)  # every keyframe sweep, through the guess
    assert np.all(turns >= 0) and turns.max() > np.radians(5)  # it spins at 0.8 rad/s over 0.25 s sweeps
    monkeypatch.undo()
    # frontend.sweep_deskew: wheels deskews every sweep through the guess, whatever the own odometry says
    log, cfg, setup, odom = _front_end({"frontend": {"sweep_deskew": "wheels"}})
    with log:
        chosen = measure_sensor(log, cfg, re05, odom, np.random.default_rng(0))
    assert np.allclose(chosen.guess_deskew_turns_rad, turns, atol=1e-12)
    with pytest.raises(ConfigError, match="sweep_deskew"):
        config_from_dict({"frontend": {"sweep_deskew": "own"}})
    log, cfg, setup, odom = _front_end({})
    with log:
        solved = measure_sensor(
            log, cfg, re05, odom, np.random.default_rng(0), deskew_extrinsic=re05.T_base_sensor_init
        )
    assert len(solved.guess_deskew_turns_rad) == 0  # through a solved extrinsic, not the guess


def test_a_lidars_keyframes_taken_while_kiss_icp_runs_are_those_of_a_second_read_with_its_whole_odometry():
    (streamed, reads), (again, reads_again) = _measured("re05", {}), _measured("re05", {}, False)
    assert (reads, reads_again) == (2, 3)  # its first cloud looked at for a time field, then one read
    assert streamed.trajectory is not None and len(streamed.planes) > 100
    _same(streamed, again)  # the sweeps deskewed by the trajectory so far as by the whole one
    assert np.allclose(streamed.guess_deskew_turns_rad, again.guess_deskew_turns_rad, atol=1e-12)


def _planes_of(P, sensor, stamp_ns):  # type: ignore[no-untyped-def]
    if stamp_ns == 13:
        raise ValueError("cloud 13 is bad")
    return [(sensor, stamp_ns, float(P.sum()))]


def test_clouds_no_helper_took_are_extracted_by_the_sensors_own_worker_in_order(monkeypatch):
    import calibtool.pipeline.measure as measure

    monkeypatch.setattr(measure, "MAX_HANDED_BYTES", 4 * 9 * 8)  # four clouds of 3 x 3 points
    helpers = PlaneHelpers.make(multiprocessing.get_context("fork"))
    slots: list = []
    for k in range(10):  # nobody serves
        slots.append(None)
        helpers.hand(slots, k, np.full((3, 3), float(k)), 100 + k, _planes_of, "lidar")
    # the first four wait in the queue; the sensor's worker extracted the others at once
    assert slots[:4] == [None] * 4 and all(s is not None for s in slots[4:])
    helpers.collect(slots, _planes_of, "lidar")  # no wait: it takes them back
    assert slots == [[("lidar", 100 + k, 9.0 * k)] for k in range(10)]


def test_a_helper_in_another_process_extracts_and_its_error_is_raised_by_the_sensors_worker():
    ctx = multiprocessing.get_context("fork")
    helpers = PlaneHelpers.make(ctx)
    helper = ctx.Process(target=helpers.serve, args=(_planes_of, "lidar"))
    helper.start()
    try:
        slots: list = []
        for k in range(20):
            slots.append(None)
            helpers.hand(slots, k, np.ones((2, 3)), 100 + k, _planes_of, "lidar")
        helpers.collect(slots, _planes_of, "lidar")
        assert slots == [[("lidar", 100 + k, 6.0)] for k in range(20)]
        helper.join(5)
        helpers = PlaneHelpers.make(ctx)
        helper = ctx.Process(target=helpers.serve, args=(_planes_of, "lidar"))
        helper.start()
        bad: list = [None]
        helpers.hand(bad, 0, np.ones((2, 3)), 13, _planes_of, "lidar")
        with pytest.raises(ValueError, match="cloud 13 is bad"):
            helpers.collect(bad, _planes_of, "lidar")
    finally:
        helper.join(5)
        assert not helper.is_alive()  # it stops once the queue is closed and empty
