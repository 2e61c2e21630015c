"""Ground truth beside a simulated log: ``LOG.truth.yaml`` and the TUM trajectory it points to.

Layout as docs/formats.md (``calibration.yaml`` layout plus ``odometry.equivalent``, ``nominal``,
``trajectory_tum``, ``scenario``, ``seed``). ``LOG`` is the log's file or directory name including
any suffix: ``run1`` (rosbag2 directory) -> ``run1.truth.yaml``; ``run1.bag`` -> ``run1.bag.truth.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibtool.errors import SimulationError
from calibtool.geometry import T_from_xyz_quat, xyz_quat_from_T, xyz_rpy_from_T
from calibtool.sim.odometry import WheelGeometry, twist_scale_equivalent

SCHEMA_VERSION = 1


def truth_paths(log_path: Path) -> tuple[Path, Path]:
    """(``LOG.truth.yaml``, ``LOG.trajectory.tum``) beside a log."""
    return (
        log_path.with_name(log_path.name + ".truth.yaml"),
        log_path.with_name(log_path.name + ".trajectory.tum"),
    )


def _floats(a: Any) -> list[float]:
    return [float(x) for x in np.asarray(a, float).reshape(-1)]


def extrinsic_entry(frame_id: str, parent_frame: str, T: NDArray[np.float64]) -> dict[str, Any]:
    """One ``sensors:`` entry of the calibration layout for ``T_parent_frame`` (4, 4)."""
    t, rpy = xyz_rpy_from_T(T)
    _, q = xyz_quat_from_T(T)
    return {
        "frame_id": frame_id,
        "parent_frame": parent_frame,
        "translation_m": _floats(t),
        "rotation_rpy_rad": _floats(rpy),
        "quaternion_xyzw": _floats(q),
    }


def diff_drive_params(g: WheelGeometry) -> dict[str, float]:
    """``diff_drive`` params of docs/formats.md."""
    return {
        "left_wheel_radius_m": float(g.left_radius_m),
        "right_wheel_radius_m": float(g.right_radius_m),
        "track_width_m": float(g.track_width_m),
    }


def build_truth(
    *,
    base_frame: str,
    true_extrinsics: Mapping[str, tuple[str, NDArray[np.float64]]],
    nominal_extrinsics: Mapping[str, tuple[str, NDArray[np.float64]]],
    true_geometry: WheelGeometry,
    nominal_geometry: WheelGeometry,
    trajectory_tum: str,
    scenario: dict[str, Any],
    seed: int,
    time_offsets_s: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """The truth document. Extrinsic maps: sensor name -> (frame_id, ``T_base_frame`` (4, 4)).

    time_offsets_s: per sensor, the clock offset ``time_offset_s`` (the sensor saw the world at
    odometry time ``stamp + time_offset_s``), written into its ``sensors`` entry; default 0.

    ``nominal`` is the ``sensors`` mapping of the /tf_static extrinsics; the nominal wheel geometry
    (what the log's odometry assumed) goes into ``scenario.nominal_odometry``.
    """
    lin, ang, curv = twist_scale_equivalent(true_geometry, nominal_geometry)
    scenario_in = scenario
    scenario = {k: v for k, v in scenario.items() if k != "effective"}
    scenario["nominal_odometry"] = {"model": "diff_drive", "params": diff_drive_params(nominal_geometry)}
    if "effective" in scenario_in:
        scenario["effective"] = scenario_in["effective"]
    sensors = {n: extrinsic_entry(f, base_frame, T) for n, (f, T) in true_extrinsics.items()}
    for n, entry in sensors.items():
        entry["time_offset_s"] = float((time_offsets_s or {}).get(n, 0.0))
    return {
        "schema_version": SCHEMA_VERSION,
        "base_frame": base_frame,
        "sensors": sensors,
        "odometry": {
            "model": "diff_drive",
            "params": diff_drive_params(true_geometry),
            "equivalent": {
                "model": "twist_scale",
                "params": {
                    "linear_scale": float(lin),
                    "angular_scale": float(ang),
                    "curvature_radpm": float(curv),
                },
            },
        },
        "nominal": {n: extrinsic_entry(f, base_frame, T) for n, (f, T) in nominal_extrinsics.items()},
        "trajectory_tum": trajectory_tum,
        "scenario": scenario,
        "seed": int(seed),
    }


def dump_truth(doc: dict[str, Any]) -> str:
    """YAML text of a truth document (plain data, key order kept)."""
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)


def tum_text(stamps_ns: NDArray[np.int64], xyz: NDArray[np.float64], yaw_rad: NDArray[np.float64]) -> str:
    """TUM lines ``t x y z qx qy qz qw`` (t in seconds, exact from ns) of planar poses (yaw about z)."""
    q = Rotation.from_euler("z", np.asarray(yaw_rad, float).reshape(-1, 1)).as_quat()
    q[q[:, 3] < 0] *= -1
    lines = ["# t x y z qx qy qz qw  (true base_link in odom; t in s)"]
    for t, p, qq in zip(stamps_ns.tolist(), xyz.tolist(), q.tolist(), strict=True):
        sec, nsec = divmod(int(t), 1_000_000_000)
        lines.append(
            f"{sec}.{nsec:09d} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"
            f" {qq[0]:.9f} {qq[1]:.9f} {qq[2]:.9f} {qq[3]:.9f}"
        )
    return "\n".join(lines) + "\n"


def load_truth(path: Path | str) -> dict[str, Any]:
    """Read a truth file (checks its layout), returning plain data."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise SimulationError(f"cannot read truth file {p}: {err}") from err
    need = (
        "schema_version",
        "base_frame",
        "sensors",
        "odometry",
        "nominal",
        "trajectory_tum",
        "scenario",
        "seed",
    )
    if not isinstance(doc, dict) or any(k not in doc for k in need):
        raise SimulationError(f"truth file {p} lacks keys; expected {', '.join(need)}")
    return doc


def truth_T(entry: Mapping[str, Any]) -> NDArray[np.float64]:
    """``T_parent_frame`` (4, 4) of one ``sensors:`` entry."""
    return T_from_xyz_quat(entry["translation_m"], entry["quaternion_xyzw"])


def load_tum(path: Path | str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(stamps_ns (N,), poses (N, 4, 4)) of a TUM file written by :func:`tum_text`."""
    stamps: list[int] = []
    rows: list[list[float]] = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise SimulationError(
                f"TUM trajectory files must have 8 entries per row, {path} has {len(parts)}"
            )
        sec, _, frac = parts[0].partition(".")
        stamps.append(int(sec) * 1_000_000_000 + int((frac + "000000000")[:9]))
        rows.append([float(x) for x in parts[1:]])
    arr = np.asarray(rows, float)
    Ts = np.repeat(np.eye(4)[None], len(arr), axis=0)
    Ts[:, :3, :3] = Rotation.from_quat(arr[:, 3:]).as_matrix()
    Ts[:, :3, 3] = arr[:, :3]
    return np.asarray(stamps, np.int64), Ts
