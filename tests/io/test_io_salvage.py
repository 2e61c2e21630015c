"""Damaged logs (cut short, one bad chunk) are read around the damage, and the loss is named."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from io_bagfactory import ODOM, Msg, odometry, store, write_ros1
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag1 import Reader

from calibtool.errors import LogError
from calibtool.io import Loss, open_log
from calibtool.model import Odometry

T0 = 1_700_000_000_000_000_000
STEP = 10_000_000
N = 400
TOPICS = ("/odom", "/wheel/odom")


def _msgs(ros: int) -> list[Msg]:
    """N odometry messages over two topics; message i has position x = i and log time T0 + i STEP."""
    ts = store(ros)
    return [
        Msg(TOPICS[i % 2], ODOM, T0 + i * STEP, odometry(ts, T0 + i * STEP, [i, 0, 0], [0, 0, 0, 1]))
        for i in range(N)
    ]


def write_mcap(path: Path) -> Path:
    """An indexed MCAP of ``_msgs`` in small zstd chunks (a dozen or more)."""
    ts = store(2)
    msgdef, _ = ts.generate_msgdef(ODOM, ros_version=2)
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=4000)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ODOM, "ros2msg", msgdef.encode())
        cids = {t: w.register_channel(t, "cdr", sid) for t in TOPICS}
        for m in _msgs(2):
            data = bytes(ts.serialize_cdr(m.msg, ODOM))
            w.add_message(cids[m.topic], log_time=m.stamp_ns, data=data, publish_time=m.stamp_ns)
        w.finish()
    return path


def write_bag(path: Path) -> Path:
    """A ROS 1 bag of ``_msgs`` in small bz2 chunks."""
    return write_ros1(path, _msgs(1), store(1), "bz2", chunk_threshold=4000)


def chunks_of(path: Path) -> list[tuple[int, int, int, int]]:
    """(record offset, record end, first index, last index) of each chunk, in file order."""
    if path.suffix == ".mcap":
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        spans = [
            (
                c.chunk_start_offset,
                c.chunk_start_offset + c.chunk_length,
                c.message_start_time,
                c.message_end_time,
            )
            for c in summary.chunk_indexes
        ]
    else:
        with Reader(path) as r:
            spans = [
                (ci.pos, r.chunks[ci.pos].datapos + r.chunks[ci.pos].datasize, ci.start_time, ci.end_time - 1)
                for ci in r.chunk_infos
            ]
    out = [(a, b, (t0 - T0) // STEP, (t1 - T0) // STEP) for a, b, t0, t1 in spans]
    assert len(out) >= 8
    return sorted(out)


def read_x(path: Path) -> tuple[list[int], list[Loss], list[str]]:
    with open_log(path) as log:
        xs = [int(r.position_xyz[0]) for r in log.messages() if isinstance(r, Odometry)]
        return xs, log.losses, log.warnings


def copy_with(src: Path, dst: Path, edit: bytes | None = None, at: int = 0, cut: int | None = None) -> Path:
    data = bytearray(src.read_bytes())
    if edit is not None:
        data[at : at + len(edit)] = edit
    dst.write_bytes(bytes(data[:cut]))
    return dst


WRITERS = {"mcap": write_mcap, "bag": write_bag}


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_cut_short_keeps_every_intact_chunk(tmp_path: Path, fmt: str) -> None:
    full = WRITERS[fmt](tmp_path / f"full.{fmt}")
    chunks = chunks_of(full)
    k = len(chunks) // 2
    start, end, first, _ = chunks[k]
    cut = copy_with(full, tmp_path / f"cut.{fmt}", cut=(start + end) // 2)
    before = (cut.read_bytes(), cut.stat().st_mtime_ns)
    xs, losses, warnings = read_x(cut)
    assert xs == list(range(first))  # every message of the chunks before the cut, in order
    assert len(losses) == 1
    loss = losses[0]
    assert loss.cut_short and loss.offset == start and loss.length == cut.stat().st_size - start
    assert {t.topic for t in loss.topics} == set(TOPICS) and not loss.exact
    assert loss.after_ns is not None and loss.after_ns <= T0 + first * STEP and loss.before_ns is None
    assert any(w.startswith(f"{cut}: cut short at byte {start}") and "/wheel/odom" in w for w in warnings)
    assert (cut.read_bytes(), cut.stat().st_mtime_ns) == before


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_one_damaged_chunk_is_skipped_with_exact_counts(tmp_path: Path, fmt: str) -> None:
    full = WRITERS[fmt](tmp_path / f"full.{fmt}")
    chunks = chunks_of(full)
    start, end, first, last = chunks[3]
    bad = copy_with(full, tmp_path / f"bad.{fmt}", b"\x00" * 40, at=(start + end) // 2)
    xs, losses, warnings = read_x(bad)
    lost = set(range(first, last + 1))
    assert xs == [i for i in range(N) if i not in lost]
    assert len(losses) == 1 and losses[0].exact and losses[0].offset == start
    counts = {t.topic: t.messages for t in losses[0].topics}
    assert counts == {t: sum(1 for i in lost if TOPICS[i % 2] == t) for t in TOPICS}
    assert losses[0].after_ns == T0 + first * STEP and losses[0].before_ns == T0 + last * STEP
    assert sum(1 for w in warnings if f"at byte {start}" in w) == 1
    assert read_x(bad)[0] == xs  # a second read finds the same


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_damaged_chunk_of_a_cut_file_is_bounded_by_its_neighbours(tmp_path: Path, fmt: str) -> None:
    full = WRITERS[fmt](tmp_path / f"full.{fmt}")
    chunks = chunks_of(full)
    start, end, first, last = chunks[2]
    cut_at = chunks[-2][0] + 30
    path = copy_with(full, tmp_path / f"both.{fmt}", b"\xff" * 40, at=(start + end) // 2, cut=cut_at)
    xs, losses, _ = read_x(path)
    assert xs == [i for i in range(chunks[-2][2]) if not first <= i <= last]
    inner = next(loss for loss in losses if not loss.cut_short)
    assert inner.offset == start and {t.topic for t in inner.topics} == set(TOPICS)
    assert inner.after_ns is not None and inner.before_ns is not None
    assert inner.after_ns < T0 + first * STEP and T0 + last * STEP < inner.before_ns
    assert inner.to_dict()["topics"] == [{"topic": t, "messages": None} for t in sorted(TOPICS)]


def test_unindexed_bag_is_read_whole(tmp_path: Path) -> None:
    """index_pos 0 in the bag header (a bag still being recorded): every message, no loss."""
    full = write_bag(tmp_path / "full.bag")
    data = full.read_bytes()
    field = data.index(b"index_pos=") + len(b"index_pos=")
    path = copy_with(full, tmp_path / "unindexed.bag", struct.pack("<Q", 0), at=field)
    xs, losses, warnings = read_x(path)
    assert xs == list(range(N)) and losses == []
    assert any("index unusable" in w and "reindex" in w for w in warnings)


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_nothing_readable_is_refused_in_one_line(tmp_path: Path, fmt: str) -> None:
    full = WRITERS[fmt](tmp_path / f"full.{fmt}")
    magic = full.read_bytes()[: 8 if fmt == "mcap" else 13]
    junk = np.random.default_rng(3).integers(0, 256, 20_000, dtype=np.uint8).tobytes()
    path = tmp_path / f"junk.{fmt}"
    path.write_bytes(magic + junk)
    with pytest.raises(LogError, match=r"with readable messages, found .*; fix: ") as info:
        open_log(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_damage_sweep_is_salvaged_or_refused(tmp_path: Path, fmt: str) -> None:
    """32 seeded damaged copies per format (cut, bit flips, zeroed ranges): each is refused in one
    line, or read with only original messages, and with a warning when any is missing."""
    full = WRITERS[fmt](tmp_path / f"full.{fmt}")
    data = full.read_bytes()
    rng = np.random.default_rng(64)
    outcomes = {"refused": 0, "salvaged": 0, "whole": 0}
    for k in range(32):
        damaged = bytearray(data)
        kind = k % 3
        if kind == 0:
            damaged = damaged[: int(rng.integers(20, len(data) - 1))]
        elif kind == 1:
            for pos in rng.integers(16, len(data), 3):
                damaged[pos] ^= 1 << int(rng.integers(0, 8))
        else:
            pos = int(rng.integers(16, len(data) - 300))
            damaged[pos : pos + int(rng.integers(1, 300))] = bytes(300)[: int(rng.integers(1, 300))]
        path = tmp_path / f"d{k}.{fmt}"
        path.write_bytes(bytes(damaged))
        try:
            xs, losses, warnings = read_x(path)
        except LogError as err:
            assert "\n" not in str(err) and "fix: " in str(err)
            outcomes["refused"] += 1
            continue
        assert set(xs) <= set(range(N)) and len(xs) == len(set(xs))
        if len(xs) < N:
            assert losses or warnings, f"copy {k} lost messages silently"
            outcomes["salvaged"] += 1
        else:
            outcomes["whole"] += 1
    assert outcomes["salvaged"] >= 8, outcomes
