"""The ROS 1 source's own message reading (memory-mapped chunks) against rosbags' reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from io_bagfactory import ODOM, STRING, Msg, odometry, store, string, write_ros1

from calibtool.errors import LogError
from calibtool.io import open_log
from calibtool.io.ros1 import Ros1BagSource

T0 = 1_700_000_000_000_000_000


def mixed_msgs(n: int = 60) -> list[Msg]:
    """Two topics of two types, stamps out of order (unsorted chunks once written in this order)."""
    ts = store(1)
    stamps = np.random.default_rng(4).permutation(n) * 1_000_000 + T0
    out = []
    for i, s in enumerate(int(v) for v in stamps):
        if i % 3:
            out.append(Msg("/odom", ODOM, s, odometry(ts, s, [i, 0, 0], [0, 0, 0, 1])))
        else:
            out.append(Msg("/chatter", STRING, s, string(ts, f"message {i} " + "x" * (i % 7))))
    return out


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_mapped_messages_match_rosbags(tmp_path: Path, compression: str | None) -> None:
    """Same connection, stamp and bytes, in the same order, with and without a time window."""
    path = write_ros1(tmp_path / "mixed.bag", mixed_msgs(), store(1), compression, chunk_threshold=900)
    source = Ros1BagSource(path)
    try:
        conns = list(source._conns.values())
        ids = [c.id for c in conns]
        assert len(source._reader.chunks) > 3
        for window in ((None, None), (T0 + 10_000_000, T0 + 40_000_000)):
            mapped = [(c, s, bytes(d)) for c, s, d in source._mapped_messages(ids, *window)]
            theirs = list(source._rosbags_messages(conns, *window))
            assert mapped == theirs and len(mapped) > 0
    finally:
        source.close()


def test_message_views_outlive_the_log(tmp_path: Path) -> None:
    """Records decoded inside the ``with`` block stay valid after it (they own their arrays)."""
    msgs = mixed_msgs(12)
    path = write_ros1(tmp_path / "odom.bag", msgs, store(1))
    with open_log(path) as log:
        recs = list(log.messages(topics=["/odom"]))
    want = [
        float(m.msg.pose.pose.position.x)
        for m in sorted(msgs, key=lambda m: m.stamp_ns)
        if m.topic == "/odom"
    ]
    assert [float(r.position_xyz[0]) for r in recs] == want


def test_damaged_message_record_loses_its_chunk(tmp_path: Path) -> None:
    """A message record whose length runs past its chunk: that chunk is skipped, its loss named."""
    path = write_ros1(tmp_path / "odom.bag", mixed_msgs(12), store(1))
    source = Ros1BagSource(path)
    entry = min(min(index) for index in source._reader.indexes.values() if index)
    record = source._reader.chunks[entry.chunk_pos].datapos + entry.offset
    source.close()
    data = bytearray(path.read_bytes())
    header_len = int.from_bytes(data[record : record + 4], "little")
    data_len_at = record + 4 + header_len
    data[data_len_at : data_len_at + 4] = (10**8).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with open_log(path) as log:
        assert list(log.messages()) == []  # one chunk only
        (loss,) = log.losses
        assert loss.exact and "runs past its chunk" in loss.reason
        assert {t.topic: t.messages for t in loss.topics} == {"/odom": 8, "/chatter": 4}
        assert any("unreadable" in w and "/odom (8 msgs)" in w for w in log.warnings)


def test_reading_after_close_says_so(tmp_path: Path) -> None:
    """A chunk wanted after the ``with`` block: LogError saying where to read (not "damaged")."""
    path = write_ros1(tmp_path / "odom.bag", mixed_msgs(30), store(1), chunk_threshold=900)
    with open_log(path) as log:
        records = log.messages(topics=["/odom"])
        next(records)
    with pytest.raises(LogError, match=r"is closed; read its messages inside the `with open_log"):
        list(records)
