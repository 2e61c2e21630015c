"""Benchmark of calibtool's log reading (run: ``.venv/bin/python bench/bench_io.py``).

(a) PointCloud2 decoding, points/s: ``calibtool.io.decode_pointcloud2`` against kiss-icp's
    ``kiss_icp.tools.point_cloud2.read_point_cloud`` on the same 100 k-point messages with a 32-byte
    layout (x y z f32, intensity f32, ring u16, time f32).
(b) Whole-log reading, MB/s: ``open_log`` + every PointCloud2 decoded, against reading the same
    file's bytes, on a ~250 MB MCAP of such clouds written to a temporary directory (removed after).
    Two raw reads: ``f.read`` of 16 MB chunks (a new buffer each, the usual idiom; the target's
    reference) and ``readinto`` one reused 16 MB buffer (no allocation: the kernel's copy alone).
    For context: reading one byte of every 64-byte cache line of the file through a memory map
    (what any reader that looks at every byte pays at least), and rosbags' ``AnyReader`` reading
    and deserializing (not decoding) the same file; the same clouds read from a ROS 1 bag and from a
    rosbag2 sqlite3 file, against readinto of those files.

The same run also times calibtool's numpy decoder (what an install without a C compiler uses).
Prints a table and writes ``bench/results/io.json``. Targets: (a) >= 1.5x kiss-icp, (b) >= 50 %.
"""

from __future__ import annotations

import json
import mmap
import platform
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from kiss_icp.tools.point_cloud2 import read_point_cloud
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from calibtool.io import POINTCLOUD2, decode_pointcloud2, open_log, pointcloud2
from calibtool.io.pointcloud2 import decoder_kind
from calibtool.model import PointCloud, PointField

N_POINTS = 100_000
N_DECODE = 20
N_LOG_MESSAGES = 78
ROUNDS = 7
RESULTS = Path(__file__).resolve().parent / "results" / "io.json"
LAYOUT = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "ring", "time"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
        "offsets": [0, 4, 8, 16, 20, 24],
        "itemsize": 32,
    }
)
DATATYPE = {"f4": 7, "u2": 4}
CONSTANTS = {
    "INT8": 1,
    "UINT8": 2,
    "INT16": 3,
    "UINT16": 4,
    "INT32": 5,
    "UINT32": 6,
    "FLOAT32": 7,
    "FLOAT64": 8,
}


def make_points(seed: int) -> np.ndarray:
    """(N_POINTS,) structured points of LAYOUT: a seeded random sweep with 1 % NaN returns."""
    rng = np.random.default_rng(seed)
    pts = np.zeros(N_POINTS, LAYOUT)
    for axis in "xyz":
        pts[axis] = rng.uniform(-30, 30, N_POINTS)
    pts["x"][rng.random(N_POINTS) < 0.01] = np.nan
    pts["intensity"] = rng.uniform(0, 255, N_POINTS)
    pts["ring"] = rng.integers(0, 32, N_POINTS)
    pts["time"] = np.sort(rng.uniform(0, 0.1, N_POINTS))
    return pts


def fields() -> list[PointField]:
    return [
        PointField(n, LAYOUT.fields[n][1], DATATYPE[LAYOUT.fields[n][0].str[1:]], 1) for n in LAYOUT.names
    ]


def kiss_message(data: bytes) -> SimpleNamespace:
    """The message interface kiss-icp reads: fields with datatype constants as attributes, data, sizes."""
    flds = [
        SimpleNamespace(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count, **CONSTANTS)
        for f in fields()
    ]
    return SimpleNamespace(
        fields=flds,
        data=data,
        point_step=32,
        row_step=32 * N_POINTS,
        width=N_POINTS,
        height=1,
        is_bigendian=False,
    )


def bench_decode() -> dict[str, float]:
    buffers = [make_points(s).tobytes() for s in range(N_DECODE)]
    kiss_msgs = [kiss_message(b) for b in buffers]
    flds = fields()

    def ours() -> None:
        for k, b in enumerate(buffers):
            decode_pointcloud2(
                b,
                fields=flds,
                height=1,
                width=N_POINTS,
                point_step=32,
                row_step=32 * N_POINTS,
                is_bigendian=False,
                stamp_ns=k,
            )

    def kiss() -> None:
        for m in kiss_msgs:
            read_point_cloud(m)

    t_ours, t_kiss = best_of(ours, 5), best_of(kiss, 5)
    with numpy_decoder():
        t_numpy = best_of(ours, 5)
    n = N_DECODE * N_POINTS
    return {
        "decoder": decoder_kind(),
        "ours_Mpts_per_s": n / t_ours / 1e6,
        "numpy_path_Mpts_per_s": n / t_numpy / 1e6,
        "kiss_icp_Mpts_per_s": n / t_kiss / 1e6,
        "ratio": t_kiss / t_ours,
        "ratio_numpy_path": t_kiss / t_numpy,
    }


@contextmanager
def numpy_decoder() -> Iterator[None]:
    """calibtool's numpy decoder (what an install without a C compiler uses), for the same run."""
    saved = pointcloud2.COMPILED
    pointcloud2.COMPILED = False
    try:
        yield
    finally:
        pointcloud2.COMPILED = saved


def best_of(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def write_log(directory: Path, storage: str = "mcap") -> Path:
    """The benchmark log: N_LOG_MESSAGES clouds as a rosbag2 directory ("mcap" or "sqlite3") or,
    for "ros1", a ROS 1 bag (uncompressed chunks)."""
    ts = get_typestore(Stores.ROS1_NOETIC if storage == "ros1" else Stores.ROS2_HUMBLE)
    PF, H, T = (
        ts.types["sensor_msgs/msg/PointField"],
        ts.types["std_msgs/msg/Header"],
        ts.types["builtin_interfaces/msg/Time"],
    )
    pf = [PF(name=f.name, offset=f.offset, datatype=f.datatype, count=1) for f in fields()]
    pts = [make_points(s) for s in range(4)]

    def messages() -> Iterator[tuple[int, bytes]]:
        for k in range(N_LOG_MESSAGES):
            stamp = 1_700_000_000_000_000_000 + k * 100_000_000
            header = {"stamp": T(sec=stamp // 10**9, nanosec=stamp % 10**9), "frame_id": "lidar"}
            msg = ts.types[POINTCLOUD2](
                header=H(seq=k, **header) if storage == "ros1" else H(**header),
                height=1,
                width=N_POINTS,
                fields=pf,
                is_bigendian=False,
                point_step=32,
                row_step=32 * N_POINTS,
                data=pts[k % 4].view(np.uint8),
                is_dense=False,
            )
            serialize = ts.serialize_ros1 if storage == "ros1" else ts.serialize_cdr
            yield stamp, serialize(msg, POINTCLOUD2)

    if storage == "ros1":
        with Writer1(directory / "clouds.bag") as writer1:
            conn = writer1.add_connection("/points", POINTCLOUD2, typestore=ts)
            for stamp, raw in messages():
                writer1.write(conn, stamp, raw)
        return directory / "clouds.bag"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(directory / "clouds", version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/points", POINTCLOUD2, typestore=ts)
        for stamp, raw in messages():
            writer.write(conn, stamp, raw)
    return directory / "clouds"


def log_file(log: Path) -> Path:
    """The file of a benchmark log (the bag itself, or the one storage file of a directory)."""
    return log if log.is_file() else next(f for f in log.iterdir() if f.suffix in (".mcap", ".db3"))


def raw_read(path: Path) -> int:
    total = 0
    with path.open("rb", buffering=0) as f:
        while chunk := f.read(1 << 24):
            total += len(chunk)
    return total


def raw_readinto(path: Path, buffer: bytearray) -> int:
    total = 0
    with path.open("rb", buffering=0) as f:
        while n := f.readinto(buffer):
            total += n
    return total


def touch_lines(path: Path) -> int:
    """One byte of every 64-byte line of the file, read through a memory map."""
    with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
        view = np.frombuffer(m, np.uint8)
        total = int(view[::64].max())
        del view
    return total


def read_log(path: Path) -> int:
    n = 0
    with open_log(path) as log:
        for rec in log.messages(types=[POINTCLOUD2]):
            assert isinstance(rec, PointCloud)
            n += len(rec.points_xyz)
    return n


def numpy_read_log(path: Path) -> int:
    with numpy_decoder():
        return read_log(path)


def anyreader_read(path: Path) -> int:
    """Context only: rosbags' AnyReader reading and deserializing the same messages (no decoding)."""
    n = 0
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            n += len(reader.deserialize(raw, conn.msgtype).data)
    return n


def bench_other_formats() -> dict[str, dict[str, float]]:
    """Context: the same clouds as a ROS 1 bag and a rosbag2 sqlite3 file, against readinto."""
    out = {}
    for storage in ("ros1", "sqlite3"):
        with tempfile.TemporaryDirectory(prefix="calibtool-bench-") as tmp:
            log = write_log(Path(tmp), storage)
            file = log_file(log)
            buffer = bytearray(1 << 24)
            read_log(log)
            t_raw = t_ours = float("inf")
            for _ in range(3):
                t_raw = min(t_raw, best_of(lambda: raw_readinto(file, buffer), 1))  # noqa: B023
                t_ours = min(t_ours, best_of(lambda: read_log(log), 1))  # noqa: B023
            size_mb = file.stat().st_size / 1e6
            out[storage] = {
                "file_MB": size_mb,
                "calibtool_MB_per_s": size_mb / t_ours,
                "raw_readinto_MB_per_s": size_mb / t_raw,
                "ratio_readinto": t_raw / t_ours,
            }
    return out


def bench_log() -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="calibtool-bench-") as tmp:
        bag = write_log(Path(tmp))
        mcap = log_file(bag)
        size_mb = mcap.stat().st_size / 1e6
        buffer = bytearray(1 << 24)
        runs = {
            "raw_read": lambda: raw_read(mcap),
            "raw_readinto": lambda: raw_readinto(mcap, buffer),
            "touch_lines": lambda: touch_lines(mcap),
            "calibtool": lambda: read_log(bag),
            "calibtool_numpy": lambda: numpy_read_log(bag),
        }
        best = dict.fromkeys(runs, float("inf"))
        read_log(bag)
        for _ in range(ROUNDS):  # alternate, best of each: the machine is shared, loads come and go
            for name, fn in runs.items():
                best[name] = min(best[name], best_of(fn, 1))
        t_any = best_of(lambda: anyreader_read(bag), 2)
    return {
        "rosbags_anyreader_deserialize_MB_per_s": size_mb / t_any,
        "file_MB": size_mb,
        **{f"{name}_MB_per_s": size_mb / t for name, t in best.items()},
        "ratio": best["raw_read"] / best["calibtool"],
        "ratio_readinto": best["raw_readinto"] / best["calibtool"],
        "ratio_numpy_path": best["raw_read"] / best["calibtool_numpy"],
        "touch_lines_over_readinto": best["raw_readinto"] / best["touch_lines"],
    }


def main() -> None:
    t0 = time.perf_counter()
    decode = bench_decode()
    log = bench_log()
    others = bench_other_formats()
    results = {
        "pointcloud2_decode": decode,
        "log_read": log,
        "log_read_other_formats": others,
        "machine": platform.processor() or platform.machine(),
        "total_s": time.perf_counter() - t0,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    rows = [
        (
            "PointCloud2 decode (100 k pts, 32 B)",
            f"{decode['ours_Mpts_per_s']:.0f} Mpts/s",
            f"kiss-icp {decode['kiss_icp_Mpts_per_s']:.1f} Mpts/s",
            f"{decode['ratio']:.1f}x",
            ">= 1.5x",
        ),
        (
            f"log read ({log['file_MB']:.0f} MB MCAP)",
            f"{log['calibtool_MB_per_s']:.0f} MB/s",
            f"raw f.read {log['raw_read_MB_per_s']:.0f} MB/s",
            f"{100 * log['ratio']:.0f} %",
            ">= 50 %",
        ),
        (
            "log read, strict reference",
            f"{log['calibtool_MB_per_s']:.0f} MB/s",
            f"raw readinto {log['raw_readinto_MB_per_s']:.0f} MB/s",
            f"{100 * log['ratio_readinto']:.0f} %",
            "",
        ),
        (
            "decode, numpy decoder",
            f"{decode['numpy_path_Mpts_per_s']:.0f} Mpts/s",
            f"kiss-icp {decode['kiss_icp_Mpts_per_s']:.1f} Mpts/s",
            f"{decode['ratio_numpy_path']:.1f}x",
            "",
        ),
        (
            "log read, numpy decoder",
            f"{log['calibtool_numpy_MB_per_s']:.0f} MB/s",
            f"raw f.read {log['raw_read_MB_per_s']:.0f} MB/s",
            f"{100 * log['ratio_numpy_path']:.0f} %",
            "",
        ),
    ]
    names = {"ros1": "ROS 1 bag", "sqlite3": "rosbag2 sqlite3"}
    rows += [
        (
            f"log read, same clouds, {names[k]}",
            f"{v['calibtool_MB_per_s']:.0f} MB/s",
            f"raw readinto {v['raw_readinto_MB_per_s']:.0f} MB/s",
            f"{100 * v['ratio_readinto']:.0f} %",
            "",
        )
        for k, v in others.items()
    ]
    print(f"decoder: {decode['decoder']}")
    print(f"{'benchmark':<38} {'calibtool':>14} {'reference':>24} {'ratio':>7} {'target':>8}")
    for r in rows:
        print(f"{r[0]:<38} {r[1]:>14} {r[2]:>24} {r[3]:>7} {r[4]:>8}")
    context = log["rosbags_anyreader_deserialize_MB_per_s"]
    print(f"context: rosbags AnyReader + deserialize only (no decoding), same file: {context:.0f} MB/s")
    touch = log["touch_lines_MB_per_s"]
    print(
        f"context: one byte of every 64-byte line through a memory map: {touch:.0f} MB/s "
        f"({100 * log['touch_lines_over_readinto']:.0f} % of readinto)"
    )
    print(f"total {results['total_s']:.1f} s; written {RESULTS}")


if __name__ == "__main__":
    main()
