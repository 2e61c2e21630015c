"""``result.json``: :class:`CalibrationResult` to plain JSON data and back (exact), strict JSON text."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from calibtool.errors import CalibtoolError, one_line
from calibtool.geometry import PARAM_NAMES_6DOF, xyz_rpy_from_T
from calibtool.model import SensorType
from calibtool.result.plain import SCHEMA_VERSION, to_plain
from calibtool.result.records import (
    SENSOR_PARAM_NAMES,
    TIME_OFFSET,
    CalibrationResult,
    FloorInfo,
    MapConsistency,
    OdometryEstimate,
    ResultStatus,
    SensorEstimate,
)
from calibtool.result.validate import Doc


def result_to_json_dict(result: CalibrationResult) -> dict[str, Any]:
    """The ``result.json`` layout (plain JSON data; non-finite numbers become null)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "status": result.status.value,
        "base_frame": result.base_frame,
        "sensors": {k: _sensor_to_json(s) for k, s in result.sensors.items()},
        "odometry": None if result.odometry is None else _odometry_to_json(result.odometry),
        "floor": None if result.floor is None else to_plain(asdict(result.floor)),
        "data_sigma": {k: (v if math.isfinite(v) else None) for k, v in result.data_sigma.items()},
        "rejections": to_plain(result.rejections),
        "map_consistency": {k: _map_consistency_to_json(m) for k, m in result.map_consistency.items()},
        "unobservable_directions": list(result.unobservable_directions),
        "notes": list(result.notes),
        "decided_by_prior": list(result.decided_by_prior),
        "timing_s": to_plain(result.timing_s),
        "convergence": to_plain(list(result.convergence)),
        "provenance": to_plain(result.provenance),
        "effective_config": to_plain(result.effective_config),
    }


def result_from_json_dict(data: Any, source: str = "result.json") -> CalibrationResult:
    """Read the ``result.json`` layout; raises :class:`CalibtoolError` naming the bad key."""
    doc = Doc(source, "result.json")
    d = doc.mapping(data, "")
    version = doc.get(d, "schema_version", "")
    if version != SCHEMA_VERSION:
        doc.fail("schema_version", f"{SCHEMA_VERSION} (this calibtool's result format)", version)
    base = doc.text(doc.get(d, "base_frame", ""), "base_frame")
    status = doc.get(d, "status", "")
    if status not in {s.value for s in ResultStatus}:
        doc.fail("status", "one of ok, degenerate, failed", status)
    sensors = doc.mapping(doc.get(d, "sensors", ""), "sensors")
    odom = doc.get(d, "odometry", "", None)
    floor = d.get("floor")
    if floor is not None:
        f = doc.mapping(floor, "floor")
        floor = FloorInfo(
            doc.number(doc.get(f, "z_base_m", "floor"), "floor.z_base_m"),
            doc.text(doc.get(f, "source", "floor"), "floor.source"),
            doc.text(doc.get(f, "statement", "floor"), "floor.statement"),
        )
    data_sigma = {
        str(k): math.inf if v is None else doc.number(v, f"data_sigma.{k}")
        for k, v in doc.mapping(d.get("data_sigma", {}), "data_sigma").items()
    }
    rejections = {
        str(k): {
            str(r): int(doc.number(n, f"rejections.{k}.{r}"))
            for r, n in doc.mapping(v, f"rejections.{k}").items()
        }
        for k, v in doc.mapping(d.get("rejections", {}), "rejections").items()
    }
    map_consistency = {  # absent from the files of older versions
        str(k): _map_consistency_from_json(doc, v, f"map_consistency.{k}")
        for k, v in doc.mapping(d.get("map_consistency", {}), "map_consistency").items()
    }
    return CalibrationResult(
        status=ResultStatus(status),
        base_frame=base,
        sensors={str(k): _sensor_from_json(doc, v, str(k), base) for k, v in sensors.items()},
        odometry=None if odom is None else _odometry_from_json(doc, odom),
        notes=tuple(doc.text(x, "notes[]") for x in doc.sequence(d, "notes")),
        unobservable_directions=tuple(
            doc.text(x, "unobservable_directions[]") for x in doc.sequence(d, "unobservable_directions")
        ),
        timing_s={
            k: math.nan if v is None else doc.number(v, f"timing_s.{k}")
            for k, v in doc.mapping(d.get("timing_s", {}), "timing_s").items()
        },
        convergence=tuple(doc.mapping(c, "convergence[]") for c in doc.sequence(d, "convergence")),
        provenance=doc.mapping(d.get("provenance", {}), "provenance"),
        effective_config=doc.mapping(d.get("effective_config", {}), "effective_config"),
        decided_by_prior=tuple(
            doc.text(x, "decided_by_prior[]") for x in doc.sequence(d, "decided_by_prior")
        ),
        floor=floor,
        data_sigma=data_sigma,
        rejections=rejections,
        map_consistency=map_consistency,
    )


_MAP_CONSISTENCY_M = ("before_median_m", "after_median_m", "before_p90_m", "after_p90_m")


def _map_consistency_to_json(m: MapConsistency) -> dict[str, Any]:
    out: dict[str, Any] = {k: (v if math.isfinite(v := getattr(m, k)) else None) for k in _MAP_CONSISTENCY_M}
    out["n_points"] = m.n_points
    return out


def _map_consistency_from_json(doc: Doc, value: Any, where: str) -> MapConsistency:
    d = doc.mapping(value, where)
    n = doc.get(d, "n_points", where)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        doc.fail(f"{where}.n_points", "a count >= 0", n)
    values = {}
    for k in _MAP_CONSISTENCY_M:
        v = doc.get(d, k, where)
        if v is None and n == 0:
            values[k] = math.nan  # no point to measure: written null
        else:
            values[k] = doc.number(v, f"{where}.{k}")
            if values[k] < 0:
                doc.fail(f"{where}.{k}", "a distance >= 0 (metres)", v)
    return MapConsistency(n_points=n, **values)


def _mount_to_json(s: SensorEstimate) -> dict[str, Any]:
    t, rpy = xyz_rpy_from_T(s.T_joint)
    return {
        "parent": s.joint[0],
        "child": s.joint[1],
        "translation_m": to_plain(t),
        "rotation_rpy_rad": to_plain(rpy),
        "T_parent_child": to_plain(s.T_joint),
        "T_parent_base": to_plain(s.T_mountparent_base),
        "T_child_sensor": to_plain(s.T_mountchild_sensor),
        "note": s.joint_note,
    }


def _sensor_to_json(s: SensorEstimate) -> dict[str, Any]:
    t0, rpy0 = xyz_rpy_from_T(s.T_base_sensor_initial)
    mount = {"mount_joint": _mount_to_json(s)} if s.mount_joint[0] else {}
    return {
        "frame_id": s.frame_id,
        "parent_frame": s.parent_frame,
        "topic": s.topic,
        "type": s.type.value,
        "translation_m": to_plain(s.translation_m),
        "rotation_rpy_rad": to_plain(s.rotation_rpy_rad),
        "quaternion_xyzw": to_plain(s.quaternion_xyzw),
        "T_base_sensor": to_plain(s.T_base_sensor),
        "time_offset_s": s.time_offset_s,
        "param_names": list(s.param_names),
        "covariance": to_plain(s.covariance),
        "sigma": s.sigma,
        "observable": to_plain(s.observable),
        "not_estimated": dict(s.not_estimated),
        "initial": {
            "translation_m": to_plain(t0),
            "rotation_rpy_rad": to_plain(rpy0),
            "T_base_sensor": to_plain(s.T_base_sensor_initial),
            "time_offset_s": s.time_offset_initial_s,
        },
        **mount,
    }


def _sensor_from_json(doc: Doc, value: Any, name: str, base: str) -> SensorEstimate:
    where = f"sensors.{name}"
    d = doc.mapping(value, where)
    T = doc.pose(d, where)
    initial = d.get("initial")
    T0 = T if initial is None else doc.pose(doc.mapping(initial, f"{where}.initial"), f"{where}.initial")
    names = tuple(doc.text(n, f"{where}.param_names[]") for n in doc.sequence(d, "param_names"))
    if names not in ((), PARAM_NAMES_6DOF, SENSOR_PARAM_NAMES):
        doc.fail(f"{where}.param_names", " ".join(SENSOR_PARAM_NAMES), list(names))
    names = names or (SENSOR_PARAM_NAMES if TIME_OFFSET in d else PARAM_NAMES_6DOF)
    init = doc.mapping(initial, f"{where}.initial") if initial is not None else {}
    sensor_type = doc.get(d, "type", where)
    if sensor_type not in {t.value for t in SensorType}:
        doc.fail(f"{where}.type", "one of " + ", ".join(t.value for t in SensorType), sensor_type)
    return doc.build(
        SensorEstimate,
        where,
        name=name,
        frame_id=doc.text(doc.get(d, "frame_id", where), f"{where}.frame_id"),
        parent_frame=doc.text(d.get("parent_frame", base), f"{where}.parent_frame"),
        topic=str(d.get("topic", "")),
        type=sensor_type,
        T_base_sensor=T,
        covariance=doc.covariance(d, names, where),
        observable=doc.mapping(d.get("observable", {}), f"{where}.observable"),
        T_base_sensor_initial=T0,
        time_offset_s=doc.number(d.get(TIME_OFFSET, 0.0), f"{where}.{TIME_OFFSET}"),
        time_offset_initial_s=doc.number(init.get(TIME_OFFSET, 0.0), f"{where}.initial.{TIME_OFFSET}"),
        not_estimated={
            str(k): doc.text(v, f"{where}.not_estimated.{k}")
            for k, v in doc.mapping(d.get("not_estimated", {}), f"{where}.not_estimated").items()
        },
        **_mount_from_json(doc, d.get("mount_joint"), f"{where}.mount_joint"),
    )


def _mount_from_json(doc: Doc, value: Any, where: str) -> dict[str, Any]:
    """SensorEstimate's mount_joint, T_mountparent_base and T_mountchild_sensor; none when absent."""
    if value is None:
        return {}
    m = doc.mapping(value, where)
    parent = doc.text(doc.get(m, "parent", where), f"{where}.parent")
    child = doc.text(doc.get(m, "child", where), f"{where}.child")
    return {
        "mount_joint": (parent, child),
        "T_mountparent_base": doc.array(doc.get(m, "T_parent_base", where), (4, 4), f"{where}.T_parent_base"),
        "T_mountchild_sensor": doc.array(
            doc.get(m, "T_child_sensor", where), (4, 4), f"{where}.T_child_sensor"
        ),
    }


def _odometry_to_json(o: OdometryEstimate) -> dict[str, Any]:
    return {
        "model": o.model,
        "params": dict(o.params),
        "sigma": o.sigma,
        "observable": to_plain(o.observable),
        "param_names": list(o.param_names),
        "covariance": to_plain(o.covariance),
        "initial": {"params": dict(o.initial_params)} if o.initial_params else None,
    }


def _odometry_from_json(doc: Doc, value: Any) -> OdometryEstimate:
    d = doc.mapping(value, "odometry")
    params = doc.params(d, "odometry")
    names = tuple(doc.text(n, "odometry.param_names[]") for n in doc.sequence(d, "param_names")) or tuple(
        params
    )
    return doc.build(
        OdometryEstimate,
        "odometry",
        model=doc.text(doc.get(d, "model", "odometry"), "odometry.model"),
        params=params,
        covariance=doc.covariance(d, names, "odometry"),
        param_names=names,
        observable=doc.mapping(d.get("observable", {}), "odometry.observable"),
        initial_params={} if d.get("initial") is None else doc.params(d["initial"], "odometry.initial"),
    )


def dumps_json(data: Any) -> str:
    """Strict JSON text (no NaN/Infinity), indented, with lists of numbers kept on one line."""
    return _dumps(data, 0) + "\n"


def _dumps(obj: Any, level: int) -> str:
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, Mapping) and obj:
        items = [f"{inner}{json.dumps(str(k))}: {_dumps(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj and not all(isinstance(v, (int, float, str, type(None))) for v in obj):
        return "[\n" + ",\n".join(inner + _dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False)


def load_result(path: Path | str) -> CalibrationResult:
    """Read a ``result.json`` (or the one inside a run directory); one-line errors on bad input."""
    p = Path(path)
    if p.is_dir():
        p = p / "result.json"
    if not p.is_file():
        raise CalibtoolError(
            f"result file {p} not found; pass the result.json (or run directory) of `calibtool solve`"
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CalibtoolError(
            one_line(f"{p} is not valid JSON ({err}); pass the result.json of `calibtool solve`")
        ) from err
    return result_from_json_dict(data, str(p))
