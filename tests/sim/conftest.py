"""Shared fixtures of the simulator tests: a small world, a light Jeeves, short motions, logs.

Logs are simulated once per test module in a temporary directory and read back with rosbags directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

#: 6 m x 5 m x 2.5 m room: inner wall faces at x = +-3, y = +-2.5, ceiling at z = 2.5
SMALL_ROOM: dict[str, Any] = {
    "name": "test_room",
    "floor": {"size_m": [8.0, 7.0]},
    "ceiling": {"height_m": 2.5},
    "enclosure": {"size_m": [6.0, 5.0], "height_m": 2.5, "thickness_m": 0.1},
    "objects": [{"type": "box", "name": "crate", "center_m": [2.0, 1.5, 0.4], "size_m": [0.8, 0.8, 0.8]}],
}

#: Jeeves with light sensors so a few seconds simulate in a fraction of a second
LIGHT_SENSORS: dict[str, Any] = {
    "sensors": {
        "re05": {"beams": 8, "azimuth_steps": 180, "rate_hz": 10.0},
        "kinect": {"resolution": [32, 24], "rate_hz": 5.0},
        "xtion": {"resolution": [24, 18], "rate_hz": 5.0},
    }
}

LIMITS = {"v_max_mps": 0.5, "w_max_radps": 1.0, "a_max_mps2": 0.5, "alpha_max_radps2": 1.5}

#: about 4 s: turn in place, then drive an arc (two curvatures)
SHORT_MOTION: dict[str, Any] = {
    "name": "short",
    "limits": LIMITS,
    "primitives": [{"spin": {"angle_rad": 1.2}}, {"arc": {"radius_m": 0.6, "angle_rad": 0.8}}],
}


@dataclass(frozen=True)
class Cloud:
    """A cloud read back: xyz (N, 3) float64 with NaN rows kept, per-point absolute stamps (N,)."""

    topic: str
    frame_id: str
    stamp_ns: int
    log_ns: int
    height: int
    width: int
    is_dense: bool
    field_names: tuple[str, ...]
    xyz: NDArray[np.float64]
    point_stamps_ns: NDArray[np.int64]
    intensity: NDArray[np.float32] | None


def _decode(msg: Any) -> tuple[NDArray[Any], tuple[str, ...]]:
    kinds = {7: "<f4", 6: "<u4"}
    names = tuple(f.name for f in msg.fields)
    dt = np.dtype(
        {
            "names": list(names),
            "formats": [kinds[f.datatype] for f in msg.fields],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    return np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dt), names


def read_clouds(log: Path) -> list[Cloud]:
    """Every PointCloud2 of a log, via rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([log]) as reader:
        conns = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/PointCloud2"]
        for conn, log_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            rec, names = _decode(msg)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            xyz = np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float64)
            t = stamp + (rec["t"].astype(np.int64) if "t" in names else np.zeros(len(rec), np.int64))
            out.append(
                Cloud(
                    conn.topic,
                    msg.header.frame_id,
                    stamp,
                    log_ns,
                    msg.height,
                    msg.width,
                    msg.is_dense,
                    names,
                    xyz,
                    t,
                    rec["intensity"].copy() if "intensity" in names else None,
                )
            )
    return out


def read_messages(log: Path, topic: str) -> list[tuple[int, Any]]:
    """(log time ns, deserialized message) of one topic, via AnyReader."""
    from rosbags.highlevel import AnyReader

    with AnyReader([log]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("sim")


@pytest.fixture(scope="module")
def short_log(sim_dir: Path) -> Any:
    """The short motion in the small room, MCAP, seed 7 (a SimulationSummary)."""
    from calibtool.pipeline.simulate import simulate

    return simulate(
        SMALL_ROOM,
        "jeeves",
        SHORT_MOTION,
        sim_dir / "short",
        fmt="mcap",
        seed=7,
        robot_overrides=LIGHT_SENSORS,
    )


@pytest.fixture(scope="module")
def short_clouds(short_log: Any) -> list[Cloud]:
    return read_clouds(short_log.log_path)


@pytest.fixture()
def small_room() -> dict[str, Any]:
    import copy

    return copy.deepcopy(SMALL_ROOM)


@pytest.fixture()
def light_sensors() -> dict[str, Any]:
    import copy

    return copy.deepcopy(LIGHT_SENSORS)


@pytest.fixture()
def short_motion() -> dict[str, Any]:
    import copy

    return copy.deepcopy(SHORT_MOTION)


@pytest.fixture()
def limits() -> dict[str, float]:
    return dict(LIMITS)


@pytest.fixture()
def clouds_of() -> Any:
    """read_clouds(log) -> list[Cloud]."""
    return read_clouds


@pytest.fixture()
def messages_of() -> Any:
    """read_messages(log, topic) -> list[(log_ns, msg)]."""
    return read_messages
