"""Malformed and unusual inputs: one clear LogError line, or a read that skips only what is bad."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zstandard
from io_bagfactory import ODOM, STRING, Msg, odometry, store, string, write_ros1, write_rosbag2
from mcap.writer import CompressionType, IndexType, Writer

from calibtool.errors import LogError
from calibtool.io import open_log
from calibtool.model import Odometry

T0 = 1_700_000_000_000_000_000


def odom_msgs(ros: int, n: int = 3) -> list[Msg]:
    ts = store(ros)
    return [Msg("/odom", ODOM, T0 + i, odometry(ts, T0 + i, [i, 0, 0], [0, 0, 0, 1])) for i in range(n)]


def one_line_error(path: Path | list[Path], match: str) -> str:
    with pytest.raises(LogError, match=match) as info:
        open_log(path)
    text = str(info.value)
    assert "\n" not in text
    assert "fix: " in text or "calibtool reads" in text
    return text


def test_nonexistent_path(tmp_path: Path) -> None:
    one_line_error(
        tmp_path / "nope.bag", r"nope\.bag: expected .*found nothing at that path; fix: check the path"
    )


def test_zero_byte_file(tmp_path: Path) -> None:
    (tmp_path / "zero.mcap").write_bytes(b"")
    one_line_error(tmp_path / "zero.mcap", r"found an empty file \(0 bytes\)")


def test_garbage_bytes(tmp_path: Path) -> None:
    path = tmp_path / "garbage.bag"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    one_line_error(path, r"found a file of unknown format \(starts with b'")


def test_ros1_magic_then_garbage(tmp_path: Path) -> None:
    path = tmp_path / "broken.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 8)
    one_line_error(
        path, r"expected a ROS 1 bag v2.0 with readable messages, found no intact message .*reindex"
    )


def test_old_ros1_version(tmp_path: Path) -> None:
    path = tmp_path / "old.bag"
    path.write_bytes(b"#ROSBAG V1.2\n" + bytes(100))
    one_line_error(path, r"found a ROS 1 bag of version 1.2; fix: convert it")


@pytest.mark.parametrize("container", ["ros1", "sqlite3", "mcap"])
@pytest.mark.parametrize("fraction", [0.4, 0.97])
def test_truncated_files(tmp_path: Path, container: str, fraction: float) -> None:
    """One chunk only: cut inside it, nothing intact is left and the file is refused; cut after it
    (in the index), every message is read without a loss. tests/io/test_io_salvage.py has files cut
    after some intact chunks."""
    if container == "ros1":
        full = write_ros1(tmp_path / "full.bag", odom_msgs(1, 50), store(1))
        match = r"with readable messages, found no intact message .*fix: run `rosbag reindex`"
    else:
        bag = write_rosbag2(tmp_path / "full", odom_msgs(2, 50), store(2), container)
        full = next(p for p in bag.iterdir() if p.name != "metadata.yaml")
        match = (
            r"truncated database"
            if container == "sqlite3"
            else r"with readable messages, found no intact message .*runs past the end .*mcap recover"
        )
    data = full.read_bytes()
    cut = tmp_path / f"cut{full.suffix}"
    cut.write_bytes(data[: int(len(data) * fraction)])
    if fraction < 0.5 or container == "sqlite3":
        one_line_error(cut, match)
    else:
        with open_log(cut) as log:
            assert len(list(log.messages())) == 50 and log.losses == []
            assert any("read by scanning its records" in w for w in log.warnings)
    assert full.read_bytes() == data


def test_directory_without_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("not a log")
    one_line_error(tmp_path, r"directory without metadata.yaml and without any .bag/.db3/.mcap file")


def test_directory_without_metadata_but_one_db3(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2))
    (bag / "metadata.yaml").unlink()
    with open_log(bag) as log:
        assert log.topics["/odom"].count == 3
        assert any("has no metadata.yaml" in w for w in log.warnings)


def test_metadata_naming_a_renamed_file(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2))
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    next(bag.glob("*.db3")).rename(bag / "renamed.db3")
    with open_log(bag) as log:
        assert log.topics["/odom"].count == 3
        assert any("b.db3, which is missing; reading renamed.db3" in w for w in log.warnings)
        assert len(list(log.messages())) == 3
    assert (bag / "metadata.yaml").read_bytes() == before["metadata.yaml"]


def test_unreadable_metadata_with_one_storage_file(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2), "mcap")
    (bag / "metadata.yaml").write_text(": : not yaml [")
    with open_log(bag) as log:
        assert log.topics["/odom"].count == 3
        assert any("metadata.yaml is unreadable" in w for w in log.warnings)


def test_metadata_naming_missing_files_and_nothing_else(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2))
    next(bag.glob("*.db3")).unlink()
    one_line_error(bag, r"metadata.yaml naming b.db3 and the directory holding no .db3/.mcap file")


def test_bare_zstd_file(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2), "sqlite3", "file")
    one_line_error(next(bag.glob("*.zstd")), r"found a zstd-compressed file; fix: pass the rosbag2 directory")


def test_sqlite_without_rosbag2_tables(tmp_path: Path) -> None:
    path = tmp_path / "other.db3"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE things (id INTEGER)")
    one_line_error(
        path, r"expected a rosbag2 sqlite3 database with tables messages and topics, found .*things"
    )


def test_sqlite_unknown_definition_encoding_is_tolerated(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2))
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        db.execute("UPDATE message_definitions SET encoding='unknown', encoded_message_definition=''")
    with open_log(db3) as log:
        assert [r.position_xyz[0] for r in log.messages()] == [0, 1, 2]


def test_corrupt_message_is_skipped_and_counted(tmp_path: Path) -> None:
    ts = store(2)
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), ts)
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        db.execute(
            "UPDATE messages SET data=? WHERE timestamp=?", (b"\x00\x01\x00\x00" + b"\x07" * 10, T0 + 1)
        )
    with open_log(db3) as log:
        assert [r.position_xyz[0] for r in log.messages()] == [0, 2]
        assert any("/odom: 1 message(s) could not be deserialized" in w for w in log.warnings)


def _mcap(
    path: Path,
    channels: list[tuple[str, str, str, str, bytes, list[bytes]]],
    profile: str = "ros2",
    stamps: list[int] | None = None,
    **writer_options: Any,
) -> Path:
    """An MCAP with (topic, msg encoding, schema name, schema encoding, schema data, messages) channels."""
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, **writer_options)
        w.start(profile=profile, library="test")
        for topic, enc, name, schema_enc, data, messages in channels:
            sid = w.register_schema(name, schema_enc, data) if name else 0
            cid = w.register_channel(topic, enc, sid)
            for i, m in enumerate(messages):
                stamp = T0 + (stamps[i] if stamps else i)
                w.add_message(cid, log_time=stamp, data=m, publish_time=stamp)
        w.finish()
    return path


def _good_odom() -> tuple[str, str, str, str, bytes, list[bytes]]:
    ts = store(2)
    msgdef, _ = ts.generate_msgdef(ODOM, ros_version=2)
    data = [bytes(ts.serialize_cdr(m.msg, ODOM)) for m in odom_msgs(2)]
    return ("/odom", "cdr", ODOM, "ros2msg", msgdef.encode(), data)


def test_mcap_bad_channels_are_skipped_by_name(tmp_path: Path) -> None:
    ts = store(2)
    text = bytes(ts.serialize_cdr(string(ts, "hi"), STRING))
    path = _mcap(
        tmp_path / "mixed.mcap",
        [
            _good_odom(),
            (
                "/add_two_ints/_service_event",
                "cdr",
                "example_interfaces/srv/AddTwoInts_Event",
                "ros2msg",
                b"int64 a\nint64 b\n---\nint64 sum\n",
                [b"\x00" * 8],
            ),
            ("/custom", "cdr", "my_pkg/msg/Custom", "ros2msg", b"other_pkg/Unknown u\n", [b"\x00" * 8]),
            ("/schemaless", "cdr", "", "", b"", [b"\x00" * 8]),
            ("/noncanonical", "cdr", "Custom", "ros2msg", b"int32 a\n", [b"\x00" * 8]),
            ("/short_name", "cdr", "std_msgs/String", "ros2msg", b"string data\n", [text]),
            ("/mouse", "json", "MouseEvent", "jsonschema", b"{}", [b"{}"]),
        ],
    )
    with open_log(path) as log:
        assert set(log.topics) == {"/odom", "/short_name"}
        assert log.topics["/short_name"].msgtype == STRING
        assert [r.position_xyz[0] for r in log.messages() if isinstance(r, Odometry)] == [0, 1, 2]
        text_warnings = " | ".join(log.warnings)
    for name, why in [
        ("/add_two_ints/_service_event", "service"),
        ("/custom", "needs other_pkg/msg/Unknown"),
        ("/schemaless", "no schema"),
        ("/noncanonical", "'Custom' is not pkg/msg/Name"),
        ("/mouse (json)", "non-ROS"),
    ]:
        assert name in text_warnings and why in text_warnings


def test_mcap_without_ros_channels(tmp_path: Path) -> None:
    path = _mcap(
        tmp_path / "json.mcap",
        [
            ("/mouse", "json", "MouseEvent", "jsonschema", b"{}", [b"{}"]),
            ("/log", "protobuf", "foxglove.Log", "protobuf", b"", [b""]),
        ],
        profile="",
    )
    one_line_error(
        path,
        r"no ROS message channels in .*json.mcap \(profile '', encodings json, protobuf\); "
        r"calibtool reads ROS 1/ROS 2 logs",
    )


def test_topic_not_in_log_or_not_decodable(tmp_path: Path) -> None:
    ts = store(2)
    msgs = [*odom_msgs(2), Msg("/chatter", STRING, T0, string(ts, "x"))]
    with open_log(write_rosbag2(tmp_path / "b", msgs, ts)) as log:
        with pytest.raises(LogError, match=r"topic /velodyne_points not in .*; readable topics there: /odom"):
            list(log.messages(topics=["/velodyne_points"]))
        with pytest.raises(
            LogError, match=r"topic /chatter .* carries std_msgs/msg/String; calibtool decodes"
        ):
            list(log.messages(topics=["/chatter"]))
        assert log.frame_id("/odom") == "odom"
        assert len(list(log.messages(topics="/odom", types="nav_msgs/Odometry"))) == 3


def test_zstd_message_compression_damage(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2), "sqlite3", "message")
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        db.execute("UPDATE messages SET data=? WHERE timestamp=?", (b"not zstd at all", T0 + 1))
    with (
        open_log(bag) as log,
        pytest.raises(LogError, match=r"expected zstd-compressed messages, found damaged"),
    ):
        list(log.messages())


def test_file_compressed_copy_is_cleaned_up(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "b", odom_msgs(2), store(2), "mcap", "file")
    zst = next(bag.glob("*.zstd"))
    assert zstandard.ZstdDecompressor().decompressobj().decompress(zst.read_bytes())[:5] == b"\x89MCAP"
    log = open_log(bag)
    tmp = Path(log._sources[0]._tmp.name)  # type: ignore[attr-defined]
    assert any(tmp.iterdir())
    log.close()
    assert not tmp.exists()
    shutil.rmtree(bag)


def test_mcap_with_ros1_messages(tmp_path: Path) -> None:
    ts = store(1)
    msgdef, _ = ts.generate_msgdef(ODOM)
    data = [bytes(ts.serialize_ros1(m.msg, ODOM)) for m in odom_msgs(1)]
    path = _mcap(
        tmp_path / "ros1.mcap",
        [("/odom", "ros1", "nav_msgs/Odometry", "ros1msg", msgdef.encode(), data)],
        profile="ros1",
    )
    with open_log(path) as log:
        assert log.topics["/odom"].msgtype == ODOM
        assert [r.position_xyz[0] for r in log.messages()] == [0, 1, 2]


def test_no_paths_and_repeated_paths(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no log given"):
        open_log([])
    bag = write_ros1(tmp_path / "a.bag", odom_msgs(1), store(1))
    with open_log([bag, str(bag)]) as log:
        assert log.topics["/odom"].count == 3
        assert any("given twice" in w for w in log.warnings)


@pytest.mark.parametrize(
    "options",
    [
        {"index_types": IndexType.NONE},
        {"use_chunking": False},
        {"index_types": IndexType.NONE, "use_chunking": False},
    ],
)
def test_mcap_without_indexes_is_scanned(tmp_path: Path, options: dict[str, Any]) -> None:
    path = _mcap(tmp_path / "plain.mcap", [_good_odom()], **options)
    with open_log(path) as log:
        info = log.topics["/odom"]
        assert (info.count, info.start_ns, info.end_ns) == (3, T0, T0 + 2)
        assert [r.position_xyz[0] for r in log.messages()] == [0, 1, 2]


def test_unindexed_mcap_out_of_time_order_is_refused(tmp_path: Path) -> None:
    path = _mcap(tmp_path / "plain.mcap", [_good_odom()], stamps=[0, 2, 1], use_chunking=False)
    with open_log(path) as log, pytest.raises(LogError, match=r"out of time order; fix: .*mcap recover"):
        list(log.messages())
