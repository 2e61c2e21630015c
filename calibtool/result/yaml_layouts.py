"""The ``calibration.yaml`` / ``LOG.truth.yaml`` layout: :class:`Calibration` to plain data and back."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from calibtool.errors import CalibtoolError, one_line
from calibtool.geometry import xyz_quat_from_T, xyz_rpy_from_T
from calibtool.model import Extrinsic
from calibtool.result.plain import SCHEMA_VERSION, to_plain
from calibtool.result.records import Calibration, OdometryParams
from calibtool.result.validate import Doc


def calibration_to_yaml_dict(calibration: Calibration) -> dict[str, Any]:
    """Plain data in the ``calibration.yaml`` layout (plus the truth keys that are set)."""
    out: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "base_frame": calibration.base_frame,
        "sensors": _sensors_yaml(calibration.sensors),
    }
    odometry = calibration.odometry
    if odometry is not None:
        out["odometry"] = {"model": odometry.model, "params": to_plain(odometry.params)}
        if calibration.odometry_equivalent is not None:
            eq = calibration.odometry_equivalent
            out["odometry"]["equivalent"] = {"model": eq.model, "params": to_plain(eq.params)}
    if calibration.nominal is not None:
        out["nominal"] = _sensors_yaml(calibration.nominal)
    if calibration.trajectory_tum is not None:
        out["trajectory_tum"] = calibration.trajectory_tum
    if calibration.scenario is not None:
        out["scenario"] = to_plain(calibration.scenario)
    if calibration.seed is not None:
        out["seed"] = int(calibration.seed)
    return out


def _sensors_yaml(sensors: Mapping[str, Extrinsic]) -> dict[str, Any]:
    out = {}
    for name, e in sensors.items():
        t, rpy = xyz_rpy_from_T(e.T_base_sensor)
        out[name] = {
            "frame_id": e.frame_id,
            "parent_frame": e.parent_frame,
            "translation_m": to_plain(t),
            "rotation_rpy_rad": to_plain(rpy),
            "quaternion_xyzw": to_plain(xyz_quat_from_T(e.T_base_sensor)[1]),
        }
        if e.time_offset_s is not None:
            out[name]["time_offset_s"] = float(e.time_offset_s)
    return out


def dumps_yaml(data: Any) -> str:
    """YAML text of plain data, keys in insertion order, floats written to round-trip exactly."""
    return yaml.safe_dump(to_plain(data), sort_keys=False, default_flow_style=None, width=110)


def calibration_from_dict(data: Any, source: str = "calibration.yaml") -> Calibration:
    """Read the ``calibration.yaml`` / ``LOG.truth.yaml`` layout; :class:`CalibtoolError` on bad data."""
    doc = Doc(source, "calibration.yaml / LOG.truth.yaml")
    d = doc.mapping(data, "")
    version = d.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        doc.fail("schema_version", str(SCHEMA_VERSION), version)
    base = doc.text(d.get("base_frame", "base_link"), "base_frame")
    odom = d.get("odometry")
    odometry = equivalent = None
    if odom is not None:
        odometry = _odometry_params(doc, odom, "odometry")
        eq = doc.mapping(odom, "odometry").get("equivalent")
        equivalent = None if eq is None else _odometry_params(doc, eq, "odometry.equivalent")
    nominal = d.get("nominal")
    traj = d.get("trajectory_tum")
    seed = d.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        doc.fail("seed", "an integer", seed)
    return Calibration(
        base_frame=base,
        sensors=_sensors_from_yaml(doc, doc.get(d, "sensors", ""), "sensors", base),
        odometry=odometry,
        odometry_equivalent=equivalent,
        nominal=None if nominal is None else _sensors_from_yaml(doc, nominal, "nominal", base),
        trajectory_tum=None if traj is None else doc.text(traj, "trajectory_tum"),
        scenario=d.get("scenario"),
        seed=seed,
        source=Path(source),
    )


def _sensors_from_yaml(doc: Doc, value: Any, where: str, base: str) -> dict[str, Extrinsic]:
    out = {}
    for name, entry in doc.mapping(value, where).items():
        w = f"{where}.{name}"
        e = doc.mapping(entry, w)
        out[str(name)] = Extrinsic(
            sensor=str(name),
            parent_frame=doc.text(e.get("parent_frame", base), f"{w}.parent_frame"),
            frame_id=doc.text(doc.get(e, "frame_id", w), f"{w}.frame_id"),
            T_base_sensor=doc.pose(e, w),
            time_offset_s=(
                None
                if e.get("time_offset_s") is None
                else doc.number(e["time_offset_s"], f"{w}.time_offset_s")
            ),
        )
    return out


def _odometry_params(doc: Doc, value: Any, where: str) -> OdometryParams:
    d = doc.mapping(value, where)
    return OdometryParams(doc.text(doc.get(d, "model", where), f"{where}.model"), doc.params(d, where))


def load_calibration(path: Path | str) -> Calibration:
    """Read a ``calibration.yaml`` or ``LOG.truth.yaml``; one-line :class:`CalibtoolError` on bad input."""
    p = Path(path)
    if not p.is_file():
        raise CalibtoolError(
            f"calibration file {p} not found; pass a calibration.yaml (from `calibtool solve`) "
            "or a LOG.truth.yaml"
        )
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise CalibtoolError(
            one_line(f"{p} is not valid YAML ({err}); pass a calibration.yaml or LOG.truth.yaml")
        ) from err
    return calibration_from_dict(data, str(p))
