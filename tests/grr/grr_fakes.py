"""Builders of small long CSVs and fake calibration results (written in tmp_path) for the Gauge R&R tests."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from calibtool.grr.data import Measurement


def rows_of(path: Path) -> list[Measurement]:
    """Long CSV rows read directly with the csv module (independent of calibtool.grr.longcsv)."""
    with path.open(newline="") as fh:
        return [
            Measurement(r["part"], r["operator"], r["trial"], float(r["value"])) for r in csv.DictReader(fh)
        ]


def write_long_csv(
    path: Path, rows: list[tuple[object, ...]], header: str = "part,operator,trial,value"
) -> Path:
    """Write a small long CSV for input tests."""
    lines = [header] + [",".join(str(c) for c in r) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def balanced_rows(
    parts: int = 3, operators: int = 2, trials: int = 2, seed: int = 0
) -> list[tuple[object, ...]]:
    """Rows of a balanced crossed study with part, operator and noise effects."""
    rng = np.random.default_rng(seed)
    rows: list[tuple[object, ...]] = []
    for p in range(1, parts + 1):
        for o in "ABCDEFG"[:operators]:
            for t in range(1, trials + 1):
                rows.append((p, o, t, round(float(p + 0.1 * (ord(o) - 65) + rng.normal(0, 0.05)), 6)))
    return rows


def result_json(
    path: Path,
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    odometry: dict[str, float] | None = None,
    status: str = "ok",
    sensor: str = "lidar",
    frame_id: str = "velodyne",
) -> Path:
    """A minimal calibtool result.json (docs/formats.md) with one sensor."""
    import json

    data = {
        "schema_version": 1,
        "status": status,
        "base_frame": "base_link",
        "sensors": {
            sensor: {
                "frame_id": frame_id,
                "parent_frame": "base_link",
                "type": "lidar",
                "translation_m": list(xyz),
                "rotation_rpy_rad": list(rpy),
            }
        },
        "odometry": {"model": "twist_scale", "params": odometry or {}},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def calibration_yaml(
    path: Path,
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    odometry: dict[str, float] | None = None,
    sensor: str = "lidar",
) -> Path:
    """A calibration.yaml-layout file (manual calibration or truth) with one sensor."""
    import yaml

    data: dict[str, object] = {
        "schema_version": 1,
        "base_frame": "base_link",
        "sensors": {
            sensor: {
                "frame_id": "velodyne",
                "parent_frame": "base_link",
                "translation_m": list(xyz),
                "rotation_rpy_rad": list(rpy),
            }
        },
    }
    if odometry is not None:
        data["odometry"] = {"model": "twist_scale", "params": odometry}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def urdf_chain(path: Path, xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> Path:
    """A URDF where velodyne hangs off base_link via a mount link; base_link itself under base_footprint.

    The base_link -> velodyne pose is ``xyz``, ``rpy`` (rotation applied in the second joint).
    """
    x, y, z = xyz
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="fake">
  <link name="base_footprint"/><link name="base_link"/><link name="mount"/><link name="velodyne"/>
  <link name="wheel"/><link name="camera"/>
  <joint name="footprint" type="fixed"><parent link="base_footprint"/><child link="base_link"/>
    <origin xyz="0 0 0.1" rpy="0 0 0.3"/></joint>
  <joint name="mount_joint" type="fixed"><parent link="base_link"/><child link="mount"/>
    <origin xyz="{x - 0.05} {y} {z - 0.02}"/></joint>
  <joint name="velodyne_joint" type="fixed"><parent link="mount"/><child link="velodyne"/>
    <origin xyz="0.05 0 0.02" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/></joint>
  <joint name="wheel_joint" type="continuous"><parent link="base_link"/><child link="wheel"/></joint>
  <joint name="camera_joint" type="fixed"><parent link="wheel"/><child link="camera"/></joint>
</robot>
""",
        encoding="utf-8",
    )
    return path
