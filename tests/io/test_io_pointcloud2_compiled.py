"""The compiled PointCloud2 entry point on its own: it refuses what would read or write out of bounds.

Its results are compared with the numpy path's in test_io_pointcloud2.py (every test there runs on both).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibtool.io import pointcloud2 as pc2

F32 = 7
XYZ_ONLY = (0, 0, F32, 4, F32, 8, F32, 0, 0, 0, 0, 0, 0)  # swap, then (offset, type) of x y z i t_a t_b

pytestmark = pytest.mark.skipif(
    pc2._compiled is None, reason="the compiled decoder (calibtool/io/_pointcloud2.c) was not built"
)


def gather(data: bytes, spec: tuple[int, ...] = XYZ_ONLY, xyz: object = None, stamps: object = None):  # type: ignore[no-untyped-def]
    out = np.empty((4, 3), np.float32) if xyz is None else xyz
    return pc2._compiled.gather(  # type: ignore[union-attr]
        data, 1, 4, 12, 48, *spec, 0, False, out, bytearray(), bytearray() if stamps is None else stamps
    )


def test_reads_a_well_formed_cloud() -> None:
    pts = np.arange(12, dtype=np.float32)
    pts[4] = np.nan
    xyz = np.empty((4, 3), np.float32)
    kept, _, _, _ = gather(pts.tobytes(), xyz=xyz)
    assert kept == 3
    np.testing.assert_array_equal(xyz[:3], pts.reshape(4, 3)[[0, 2, 3]])


def test_refuses_short_data() -> None:
    with pytest.raises(ValueError, match="data holds 47 bytes; the layout needs 48"):
        gather(bytes(47))


def test_refuses_short_outputs() -> None:
    with pytest.raises(ValueError, match="xyz_out holds 36 bytes; 48 needed"):
        gather(bytes(48), xyz=np.empty((3, 3), np.float32))
    with_time = (0, 0, F32, 4, F32, 8, F32, 0, 0, 8, F32, 0, 0)
    with pytest.raises(ValueError, match="stamps_out holds 0 bytes; 32 needed"):
        gather(bytes(48), with_time)


def test_refuses_fields_outside_the_point() -> None:
    with pytest.raises(ValueError, match=r"field z .* does not fit in point_step 12"):
        gather(bytes(48), (0, 0, F32, 4, F32, 9, F32, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match="x, y, z must be FLOAT32 or FLOAT64"):
        gather(bytes(48), (0, 0, 6, 4, F32, 8, F32, 0, 0, 0, 0, 0, 0))


def test_refuses_read_only_outputs() -> None:
    with pytest.raises(TypeError, match="read-write"):
        gather(bytes(48), xyz=bytes(48))


def test_random_arguments_never_reach_outside_the_buffers() -> None:
    """A valid call with one argument made wrong at random (sizes, offsets, types, buffers): a
    result within bounds or a ValueError, never a crash (the C code checks everything itself,
    whatever the Python side validated)."""
    rng = np.random.default_rng(7)
    weird = [-(2**62), -9, -1, 0, 1, 3, 9, 13, 31, 33, 2**31, 2**40, 2**62]
    outcomes = {"ok": 0, "refused": 0}
    for _ in range(3000):
        height, width = int(rng.integers(1, 4)), int(rng.integers(0, 8))
        t_a = int(rng.choice([0, 5, 6, 7, 8]))
        t_b = 6 if t_a in (5, 6) and rng.random() < 0.5 else 0
        spec = [int(rng.integers(0, 2)), 0, 7, 4, 7, 8, 7, 16, int(rng.integers(0, 9)), 24, t_a, 28, t_b]
        args = [height, width, 32, 32 * width, *spec]
        sizes = [height * width * k for k in (32, 12, 4, 8)]
        if rng.random() < 0.8:
            k = int(rng.integers(0, len(args) + len(sizes)))
            if k < len(args):
                args[k] = int(rng.choice(weird))
            else:
                sizes[k - len(args)] = max(0, sizes[k - len(args)] + int(rng.choice([-9, -1, 1])))
        data, *outs = (bytes(sizes[0]), *(bytearray(v) for v in sizes[1:]))
        absolute = bool(rng.integers(0, 2))
        try:
            kept, _, _, _ = pc2._compiled.gather(data, *args, 0, absolute, *outs)  # type: ignore[union-attr]
        except (ValueError, OverflowError):
            outcomes["refused"] += 1
            continue
        assert 0 <= kept <= max(args[0] * args[1], 0)
        outcomes["ok"] += 1
    assert outcomes["ok"] > 300 and outcomes["refused"] > 300, outcomes
