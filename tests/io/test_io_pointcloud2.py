"""PointCloud2 decoding: layouts, organized clouds, time conventions, malformed messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from io_bagfactory import PC2, Msg, pointcloud2, store, write_rosbag2

from calibtool.errors import LogError
from calibtool.io import decode_pointcloud2, open_log
from calibtool.io import pointcloud2 as pc2
from calibtool.model import PointField

STAMP = 1_700_000_000_123_456_789
F32, F64, U8, U16, U32, I16 = 7, 8, 2, 4, 6, 3


def fields(*spec: tuple[str, int, int]) -> list[PointField]:
    return [PointField(name, offset, datatype, 1) for name, offset, datatype in spec]


XYZ = (("x", 0, F32), ("y", 4, F32), ("z", 8, F32))
NOT_BUILT = "the compiled decoder (calibtool/io/_pointcloud2.c) was not built: no C compiler at install"


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def decoder(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test here runs on both decoders: the compiled single pass and the numpy path."""
    if request.param == "compiled" and pc2._compiled is None:
        pytest.skip(NOT_BUILT)
    monkeypatch.setattr(pc2, "COMPILED", request.param == "compiled")
    return str(request.param)


def decode(data: bytes, flds: list[PointField], width: int, point_step: int, **kw: object):  # type: ignore[no-untyped-def]
    args = {
        "height": 1,
        "width": width,
        "point_step": point_step,
        "row_step": width * point_step,
        "is_bigendian": False,
        "stamp_ns": STAMP,
    }
    args.update(kw)
    return decode_pointcloud2(data, fields=flds, **args)  # type: ignore[arg-type]


def test_organized_cloud_with_nans_and_row_padding() -> None:
    rng = np.random.default_rng(1)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "timestamp"],
            "formats": ["<f4", "<f4", "<f4", "<f8"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 24,
        }
    )
    pts = np.zeros((4, 5), dtype=dt)
    for axis in "xyz":
        pts[axis] = rng.uniform(0.5, 5, (4, 5))
    pts["x"][1, 2] = np.nan
    pts["z"][3, 0] = np.inf
    pts["timestamp"] = 1.7e9 + np.arange(20).reshape(4, 5) * 0.001
    padding = 8
    data = b"".join(row.tobytes() + b"\xff" * padding for row in pts)
    flds = fields(*XYZ, ("timestamp", 16, F64))
    cloud = decode(data, flds, 5, 24, height=4, row_step=5 * 24 + padding)
    assert (cloud.height, cloud.width, cloud.n_raw) == (4, 5, 20)
    assert cloud.points_xyz.shape == (18, 3) and np.isfinite(cloud.points_xyz).all()
    xyz = np.stack([pts[a] for a in "xyz"], -1).reshape(-1, 3)
    valid = np.isfinite(xyz).all(-1)
    np.testing.assert_array_equal(cloud.points_xyz, xyz[valid])
    seconds = pts["timestamp"].reshape(-1)[valid]
    whole = np.floor(seconds)
    want = whole.astype(np.int64) * 10**9 + np.rint((seconds - whole) * 1e9).astype(np.int64)
    np.testing.assert_array_equal(cloud.point_stamps_ns, want)


def test_organized_cloud_from_message_masks_time_with_points() -> None:
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "t"],
            "formats": ["<f4", "<f4", "<f4", "<u4"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 20,
        }
    )
    pts = np.zeros((2, 3), dtype=dt)
    pts["x"] = [[1, np.nan, 3], [4, 5, 6]]
    pts["t"] = np.arange(6).reshape(2, 3) * 1000
    msg = pointcloud2(store(2), STAMP, "cam", pts.reshape(-1), height=2, row_padding=4, is_dense=False)
    flds = [PointField(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    cloud = decode(bytes(msg.data), flds, 3, 20, height=2, row_step=msg.row_step)
    assert msg.row_step == 64 and cloud.n_raw == 6
    np.testing.assert_array_equal(cloud.points_xyz[:, 0], [1, 3, 4, 5, 6])
    np.testing.assert_array_equal(cloud.point_stamps_ns, STAMP + np.array([0, 2, 3, 4, 5]) * 1000)


@pytest.mark.parametrize(
    ("values", "fmt", "header_ns", "absolute"),
    [
        (np.array([-0.05, 0.0, 0.049]), "<f4", STAMP, False),  # relative, before and after the stamp
        (np.array([0.0, 0.02, 0.04]), "<f8", STAMP, False),
        (np.array([100.01, 100.02, 100.03]), "<f8", 100_000_000_000, True),  # simulated clock, absolute
        (np.array([1.7e9 + 0.1, 1.7e9 + 0.2, 1.7e9 + 0.3]), "<f8", 0, True),  # epoch seconds
        (np.array([0, 5_000_000, 99_000_000]), "<u4", STAMP, False),  # ns offsets
        (np.array([STAMP, STAMP + 10, STAMP + 20]), "<u8", STAMP, True),
    ],
)
def test_time_field_units_and_reference(values: np.ndarray, fmt: str, header_ns: int, absolute: bool) -> None:
    datatype = {"<f4": F32, "<f8": F64, "<u4": U32, "<u8": None}[fmt]
    if datatype is None:  # no u64 PointField type: split the absolute ns into time_sec + time_nsec
        dt = np.dtype(
            {
                "names": ["x", "y", "z", "time_sec", "time_nsec"],
                "formats": ["<f4"] * 3 + ["<u4", "<u4"],
                "offsets": [0, 4, 8, 12, 16],
                "itemsize": 20,
            }
        )
        pts = np.zeros(3, dt)
        pts["time_sec"], pts["time_nsec"] = values // 10**9, values % 10**9
        flds = fields(*XYZ, ("time_sec", 12, U32), ("time_nsec", 16, U32))
    else:
        dt = np.dtype(
            {
                "names": ["x", "y", "z", "time"],
                "formats": ["<f4"] * 3 + [fmt],
                "offsets": [0, 4, 8, 12],
                "itemsize": 12 + np.dtype(fmt).itemsize,
            }
        )
        pts = np.zeros(3, dt)
        pts["time"] = values
        flds = fields(*XYZ, ("time", 12, datatype))
    cloud = decode(pts.tobytes(), flds, 3, dt.itemsize, stamp_ns=header_ns)
    stored = pts["time"].astype(np.float64) if datatype in (F32, F64) else values
    if datatype in (F32, F64):
        if absolute:
            whole = np.floor(stored)
            want = whole.astype(np.int64) * 10**9 + np.rint((stored - whole) * 1e9).astype(np.int64)
        else:
            want = header_ns + np.rint(stored * 1e9).astype(np.int64)
    else:
        want = np.asarray(values, np.int64) + (0 if absolute else header_ns)
    np.testing.assert_array_equal(cloud.point_stamps_ns, want)


@pytest.mark.parametrize("name", ["t", "time", "timestamp", "offset_time"])
def test_time_field_names(name: str) -> None:
    dt = np.dtype(
        {
            "names": ["x", "y", "z", name],
            "formats": ["<f4"] * 3 + ["<u4"],
            "offsets": [0, 4, 8, 12],
            "itemsize": 16,
        }
    )
    pts = np.zeros(2, dt)
    pts[name] = [10, 20]
    cloud = decode(pts.tobytes(), fields(*XYZ, (name, 12, U32)), 2, 16)
    np.testing.assert_array_equal(cloud.point_stamps_ns, [STAMP + 10, STAMP + 20])


def test_intensity_of_any_numeric_type_becomes_float32() -> None:
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": ["<f4"] * 3 + ["<i2"],
            "offsets": [0, 4, 8, 12],
            "itemsize": 14,
        }
    )
    pts = np.zeros(3, dt)
    pts["intensity"] = [-3, 0, 300]
    cloud = decode(pts.tobytes(), fields(*XYZ, ("intensity", 12, I16)), 3, 14)
    assert cloud.intensity is not None and cloud.intensity.dtype == np.float32
    np.testing.assert_array_equal(cloud.intensity, [-3, 0, 300])


def test_non_contiguous_and_float64_xyz() -> None:
    dt = np.dtype(
        {"names": ["z", "x", "y"], "formats": ["<f8", "<f4", ">f4"], "offsets": [0, 8, 12], "itemsize": 16}
    )
    pts = np.zeros(2, dt)
    pts["x"], pts["y"], pts["z"] = [1, 2], [3, 4], [5, 6]
    cloud = decode(
        pts.tobytes(),
        [PointField("z", 0, F64, 1), PointField("x", 8, F32, 1), PointField("y", 12, F32, 1)],
        2,
        16,
    )
    assert cloud.points_xyz.dtype == np.float32
    # "y" was written big-endian while the message says little-endian: it must come back byte-swapped
    np.testing.assert_array_equal(cloud.points_xyz[:, 0], [1, 2])
    np.testing.assert_array_equal(cloud.points_xyz[:, 2], [5, 6])
    assert not np.array_equal(cloud.points_xyz[:, 1], [3, 4])


def test_empty_cloud() -> None:
    cloud = decode(b"", fields(*XYZ, ("intensity", 12, F32)), 0, 16)
    assert cloud.points_xyz.shape == (0, 3) and cloud.n_raw == 0 and cloud.intensity is not None


@pytest.mark.parametrize(
    ("flds", "width", "step", "data_len", "match"),
    [
        (
            fields(("y", 4, F32), ("z", 8, F32), ("rgb", 12, F32)),
            2,
            16,
            32,
            r"lacks field\(s\) x; fields found: y:f4@4 z:f4@8 rgb:f4@12",
        ),
        (
            fields(*XYZ, ("intensity", 12, F32)),
            2,
            14,
            28,
            r"field 'intensity' .* does not fit in point_step 14",
        ),
        (fields(*XYZ), 4, 12, 40, r"data has 40 bytes; expected height\*width\*point_step = 1\*4\*12 = 48"),
        (fields(("x", 0, U16), ("y", 2, U16), ("z", 4, U16)), 2, 6, 12, r"x/y/z must be FLOAT32 or FLOAT64"),
        (fields(*XYZ), 2, 0, 0, r"point_step is 0"),
    ],
)
def test_malformed_layouts_raise(
    flds: list[PointField], width: int, step: int, data_len: int, match: str
) -> None:
    with pytest.raises(LogError, match=match):
        decode(bytes(data_len), flds, width, step)


def test_malformed_cloud_in_a_log_names_topic(tmp_path: Path) -> None:
    ts = store(2)
    pts = np.zeros(
        4, np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12})
    )
    bad = pointcloud2(ts, STAMP, "lidar", pts, data=bytes(40))
    path = write_rosbag2(tmp_path / "bad", [Msg("/points", PC2, STAMP, bad)], ts, "mcap")
    with (
        open_log(path) as log,
        pytest.raises(LogError, match=r"^/points at 1700000000.123 s: PointCloud2 data"),
    ):
        list(log.messages())


def test_all_points_invalid() -> None:
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "t"],
            "formats": ["<f4"] * 3 + ["<u4"],
            "offsets": [0, 4, 8, 12],
            "itemsize": 16,
        }
    )
    pts = np.zeros(3, dt)
    pts["y"] = np.nan
    cloud = decode(pts.tobytes(), fields(*XYZ, ("t", 12, U32)), 3, 16)
    assert cloud.points_xyz.shape == (0, 3) and cloud.n_raw == 3
    assert cloud.point_stamps_ns is not None and cloud.point_stamps_ns.shape == (0,)


# -- the block-wise gather and the fast stamp conversion, against a field-at-a-time reference ----

CODES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
TIME_NAMES = ("t", "time", "timestamp", "offset_time")


def reference_decode(
    pts: np.ndarray, stamp_ns: int
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """points_xyz, point_stamps_ns, intensity of a structured array, one field at a time, as the
    module docstring specifies them."""
    flat = pts.reshape(-1)
    names = flat.dtype.names or ()
    xyz = np.stack([flat[a].astype(np.float32) for a in "xyz"], -1).reshape(-1, 3)
    valid = np.isfinite(xyz).all(-1)
    intensity = flat["intensity"].astype(np.float32)[valid] if "intensity" in names else None
    name = next((n for n in TIME_NAMES if n in names), None)
    if name is None and not {"time_sec", "time_nsec"} <= set(names):
        return xyz[valid], None, intensity
    if name is None:
        values = flat["time_sec"].astype(np.int64) * 10**9 + flat["time_nsec"].astype(np.int64)
        is_float = False
    else:
        is_float = flat[name].dtype.kind == "f"
        values = flat[name].astype(np.float64 if is_float else np.int64)
    if is_float:
        values = np.where(np.isfinite(values), values, 0.0)
    hi_s = float(np.abs(values).max()) / (1.0 if is_float else 1e9)
    stamp_s = stamp_ns / 1e9
    absolute = hi_s >= 1e6 or (hi_s > 10 and stamp_s > 0 and abs(hi_s - stamp_s) <= 10)
    if not is_float:
        stamps = values + (0 if absolute else stamp_ns)
    elif absolute:
        whole = np.floor(values)
        stamps = whole.astype(np.int64) * 10**9 + np.rint((values - whole) * 1e9).astype(np.int64)
    else:
        stamps = stamp_ns + np.rint(values * 1e9).astype(np.int64)
    return xyz[valid], stamps[valid], intensity


def random_cloud(rng: np.random.Generator) -> tuple[np.ndarray, list[PointField], int, bool]:
    """A random layout (types, order, gaps, endianness, time convention) filled with random points."""
    extras = [
        [],
        ["intensity"],
        ["intensity", "t"],
        ["time"],
        ["timestamp", "intensity"],
        ["time_sec", "time_nsec"],
    ]
    names = ["x", "y", "z", *extras[rng.integers(len(extras))]]
    types = {n: 7 if n in "xyz" else int(rng.choice([2, 4, 7, 8])) for n in names}
    if rng.random() < 0.3:
        types.update({n: 8 for n in "xyz"})
    types.update({n: int(rng.choice([5, 6, 7, 8])) for n in names if n in TIME_NAMES})
    types.update({n: 6 for n in names if n.startswith("time_")})
    offsets, pos = {}, 0
    for k in rng.permutation(len(names)) if rng.random() < 0.3 else range(len(names)):
        pos += int(rng.integers(0, 3)) if rng.random() < 0.3 else 0
        offsets[names[k]] = pos
        pos += np.dtype(CODES[types[names[k]]]).itemsize
    big = bool(rng.random() < 0.2)
    order = ">" if big else "<"
    dt = np.dtype(
        {
            "names": names,
            "formats": [order + CODES[types[n]] for n in names],
            "offsets": [offsets[n] for n in names],
            "itemsize": pos + int(rng.integers(0, 4)),
        }
    )
    n = int(rng.integers(1, 400))
    pts = np.zeros(n, dt)
    for a in "xyz":
        pts[a] = rng.uniform(-50, 50, n)
        pts[a][rng.random(n) < rng.choice([0.0, 0.02, 0.5])] = rng.choice([np.nan, np.inf, -np.inf])
    stamp = int(rng.choice([STAMP, 40_000_000_000, 0]))
    for name in set(names) & set(TIME_NAMES):
        if types[name] in (7, 8):
            kind = rng.integers(3)
            pts[name] = [
                rng.uniform(0, 0.1, n),
                stamp / 1e9 + rng.uniform(0, 0.1, n),
                rng.uniform(-5, 20, n),
            ][kind]
            pts[name][rng.random(n) < 0.05] = np.nan
        else:
            pts[name] = rng.integers(-(10**8) if types[name] == 5 else 0, 10**8, n)
    if "time_sec" in names:
        pts["time_sec"], pts["time_nsec"] = STAMP // 10**9, rng.integers(0, 10**9, n)
    if "intensity" in names:
        pts["intensity"] = rng.integers(0, 200, n)
    flds = [PointField(nm, offsets[nm], types[nm], 1) for nm in names]
    return pts, flds, stamp, big


@pytest.mark.parametrize("block_bytes", [1, 100, 1 << 18])
def test_random_layouts_match_reference(block_bytes: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("calibtool.io.pointcloud2.BLOCK_BYTES", block_bytes)
    rng = np.random.default_rng(2024)
    for _ in range(150):
        pts, flds, stamp, big = random_cloud(rng)
        cloud = decode(pts.tobytes(), flds, len(pts), pts.dtype.itemsize, stamp_ns=stamp, is_bigendian=big)
        xyz, stamps, intensity = reference_decode(pts, stamp)
        assert cloud.points_xyz.flags.c_contiguous and cloud.points_xyz.dtype == np.float32
        np.testing.assert_array_equal(cloud.points_xyz, xyz)
        for got, want in ((cloud.point_stamps_ns, stamps), (cloud.intensity, intensity)):
            assert (got is None) == (want is None)
            if want is not None:
                assert got is not None and got.dtype == want.dtype
                np.testing.assert_array_equal(got, want)


def test_relative_float_times_round_half_to_even() -> None:
    """Offsets whose ns value is exactly halfway between integers round as np.rint does."""
    dt = np.dtype({"names": ["x", "y", "z", "time"], "formats": ["<f4"] * 3 + ["<f8"], "itemsize": 20})
    seconds = np.array([0.5e-9, 1.5e-9, 2.5e-9, -0.5e-9, -1.5e-9, 0.0, -0.0, 9.999999, 123.4567e-9])
    pts = np.zeros(len(seconds), dt)
    pts["time"] = seconds
    cloud = decode(pts.tobytes(), fields(*XYZ, ("time", 12, F64)), len(pts), 20)
    np.testing.assert_array_equal(cloud.point_stamps_ns, STAMP + np.rint(seconds * 1e9).astype(np.int64))


def test_record_owns_its_arrays() -> None:
    """Decoding copies: the record neither shares memory with nor changes with the message buffer."""
    dt = np.dtype(
        {"names": ["x", "y", "z", "intensity", "t"], "formats": ["<f4"] * 4 + ["<u4"], "itemsize": 20}
    )
    for nan in (False, True):
        pts = np.zeros(6, dt)
        pts["x"], pts["intensity"], pts["t"] = np.arange(6), 7, 10
        if nan:
            pts["y"][2] = np.nan
        buf = bytearray(pts.tobytes())
        cloud = decode(memoryview(buf), fields(*XYZ, ("intensity", 12, F32), ("t", 16, U32)), 6, 20)
        before = [a.copy() for a in (cloud.points_xyz, cloud.intensity, cloud.point_stamps_ns)]
        arr = np.frombuffer(buf, np.uint8)
        for a in (cloud.points_xyz, cloud.intensity, cloud.point_stamps_ns):
            assert not np.shares_memory(a, arr)
        buf[:] = bytes(len(buf))
        for a, b in zip((cloud.points_xyz, cloud.intensity, cloud.point_stamps_ns), before, strict=True):
            np.testing.assert_array_equal(a, b)


def test_absolute_times_found_beyond_the_sample() -> None:
    """One absolute stamp among offsets, off the sampled points: the whole cloud is absolute, as the
    numpy rules decide over all points (the compiled pass guesses from a sample, then corrects)."""
    n = 3000
    dt = np.dtype({"names": ["x", "y", "z", "t"], "formats": ["<f4"] * 3 + ["<f8"], "itemsize": 20})
    pts = np.zeros(n, dt)
    pts["x"] = np.arange(n)
    pts["t"] = np.linspace(0, 0.1, n)
    pts["t"][5] = 1.7e9
    pts["y"][7] = np.nan  # not a finite point: its time still counts
    assert 5 % pc2.TIME_SAMPLE_STEP != 0
    cloud = decode(pts.tobytes(), fields(*XYZ, ("t", 12, F64)), n, 20)
    xyz, stamps, _ = reference_decode(pts, STAMP)
    np.testing.assert_array_equal(cloud.points_xyz, xyz)
    np.testing.assert_array_equal(cloud.point_stamps_ns, stamps)
    assert cloud.point_stamps_ns is not None and cloud.point_stamps_ns[0] == 0


def test_sparse_clouds_get_arrays_of_their_own_size() -> None:
    """A cloud that keeps few of its points does not hold the memory of the dropped ones."""
    n = 1000
    dt = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "itemsize": 12})
    pts = np.zeros(n, dt)
    pts["x"][100:] = np.nan
    cloud = decode(pts.tobytes(), fields(*XYZ), n, 12)
    assert cloud.points_xyz.shape == (100, 3)
    assert cloud.points_xyz.base is None or cloud.points_xyz.base.nbytes <= 100 * 12
