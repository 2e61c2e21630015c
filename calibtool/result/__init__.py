"""The calibration result and its files, one module per concern.

- ``records``: :class:`CalibrationResult`, :class:`SensorEstimate`, :class:`OdometryEstimate`,
  :class:`Calibration` (the ``calibration.yaml`` values) and the smaller records; no I/O.
- ``json_io``: ``result.json`` to and from :class:`CalibrationResult`, strict JSON text.
- ``yaml_layouts``: ``calibration.yaml`` / ``LOG.truth.yaml`` to and from :class:`Calibration`.
- ``validate``: checked reading of plain data with one-line errors naming file and key.
- ``provenance``: versions, input hashes, seed and command of a run.
- ``display``: display units, status words, the plain-text summary.

``calibtool.report`` renders a result into a run directory; nothing here imports it.
"""

from calibtool.result.display import STATUS_WORDS, display_value, format_quantity, result_summary_text
from calibtool.result.json_io import dumps_json, load_result, result_from_json_dict, result_to_json_dict
from calibtool.result.plain import SCHEMA_VERSION
from calibtool.result.provenance import build_provenance, dependency_versions, sha256_file
from calibtool.result.records import (
    ANGLE_PARAMS,
    Calibration,
    CalibrationResult,
    FloorInfo,
    MapConsistency,
    Observability,
    OdometryEstimate,
    OdometryParams,
    ParameterValue,
    ReportData,
    ResultStatus,
    SensorEstimate,
    TrajectoryOut,
    deep_equal,
    param_unit,
)
from calibtool.result.yaml_layouts import (
    calibration_from_dict,
    calibration_to_yaml_dict,
    dumps_yaml,
    load_calibration,
)

__all__ = [
    "ANGLE_PARAMS",
    "SCHEMA_VERSION",
    "STATUS_WORDS",
    "Calibration",
    "CalibrationResult",
    "FloorInfo",
    "MapConsistency",
    "Observability",
    "OdometryEstimate",
    "OdometryParams",
    "ParameterValue",
    "ReportData",
    "ResultStatus",
    "SensorEstimate",
    "TrajectoryOut",
    "build_provenance",
    "calibration_from_dict",
    "calibration_to_yaml_dict",
    "deep_equal",
    "dependency_versions",
    "display_value",
    "dumps_json",
    "dumps_yaml",
    "format_quantity",
    "load_calibration",
    "load_result",
    "param_unit",
    "result_from_json_dict",
    "result_summary_text",
    "result_to_json_dict",
    "sha256_file",
]
