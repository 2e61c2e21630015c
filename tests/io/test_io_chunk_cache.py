"""Decompressed MCAP chunks are kept for the next pass over the file, within a byte bound."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibtool.io import mcap_source, open_log
from calibtool.model import Odometry, PointCloud

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "jeeves_room_fig8"  # zstd chunks


def _count_decompress(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls: list[int] = []
    original = mcap_source._decompress

    def counting(compression, data, size):  # type: ignore[no-untyped-def]
        calls.append(size)
        return original(compression, data, size)

    monkeypatch.setattr(mcap_source, "_decompress", counting)
    return calls


def _passes(topics: list[str]) -> list[list[object]]:
    with open_log([SAMPLE]) as log:
        return [list(log.messages(topics=topics)) for _ in range(2)]


def test_second_pass_reuses_the_decompressed_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _count_decompress(monkeypatch)
    first, second = _passes(["/odom", "/re05/points"])
    n_first = len(calls)
    assert n_first > 1 and len(calls) == n_first  # nothing decompressed again in the second pass
    assert len(first) == len(second) > 0
    for a, b in zip(first, second, strict=True):
        assert type(a) is type(b) and a.stamp_ns == b.stamp_ns  # type: ignore[attr-defined]
        if isinstance(a, PointCloud):
            assert np.array_equal(a.points_xyz, b.points_xyz)  # type: ignore[attr-defined]
        if isinstance(a, Odometry):
            assert np.array_equal(a.position_xyz, b.position_xyz)  # type: ignore[attr-defined]


def test_a_cache_smaller_than_one_chunk_decompresses_every_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mcap_source, "CHUNK_CACHE_BYTES", 1)
    calls = _count_decompress(monkeypatch)
    first, second = _passes(["/odom"])
    assert len(calls) % 2 == 0 and len(calls) >= 2
    assert [m.stamp_ns for m in first] == [m.stamp_ns for m in second]  # type: ignore[attr-defined]
