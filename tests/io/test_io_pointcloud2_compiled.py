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
