"""Study files: result.json, manual calibration.yaml and URDF results mapped to parts, operators, trials."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from grr_fakes import calibration_yaml, result_json, urdf_chain

from calibtool.errors import GrrError
from calibtool.grr.inputs import load_input
from calibtool.grr.study import StudyInput
from calibtool.pipeline.grr import grr_analyze

PARTS = {
    "mountA": (0.30, 0.00, 0.50, 0.00, 0.02, 0.01),
    "mountB": (0.32, 0.01, 0.52, 0.01, 0.03, -0.02),
    "mountC": (0.28, -0.01, 0.49, -0.01, 0.01, 3.14),
}
OPERATORS = ("active", "figure8", "manual")


def _pose(part: str, op: str, trial: int) -> np.ndarray:
    """Deterministic pose: part value + operator offset + trial noise (m, rad)."""
    j = OPERATORS.index(op)
    i = list(PARTS).index(part)
    noise = (1 if trial == 1 else -1) * 0.0004 * (1 + j) + 0.0001 * i * j
    return np.array(PARTS[part]) + 0.002 * j + noise


def _odometry(part: str, op: str, trial: int) -> dict[str, float]:
    j, i = OPERATORS.index(op), list(PARTS).index(part)
    return {
        "linear_scale": 1.0 + 0.003 * i + 0.001 * j * trial,
        "angular_scale": 1.0 + 0.002 * i - 0.001 * trial,
    }


def _write_result(root: Path, part: str, op: str, trial: int) -> str:
    v = [float(c) for c in _pose(part, op, trial)]
    xyz, rpy = (v[0], v[1], v[2]), (v[3], v[4], v[5])
    if op != "manual":
        path = result_json(
            root / f"runs/{part}_{op}_{trial}/result.json", xyz, rpy, _odometry(part, op, trial)
        )
        return str(path.relative_to(root))
    if part == "mountA":
        return str(calibration_yaml(root / f"manual/{part}_{trial}.yaml", xyz, rpy).relative_to(root))
    return str(urdf_chain(root / f"manual/{part}_{trial}.urdf", xyz, rpy).relative_to(root))


def make_study(root: Path, operators: tuple[str, ...] = OPERATORS, **extra: object) -> Path:
    trials = [
        {"result": _write_result(root, p, o, t), "part": p, "operator": o, "trial": t}
        for p in PARTS
        for o in operators
        for t in (1, 2)
    ]
    calibration_yaml(
        root / "truth/mountA.truth.yaml",
        PARTS["mountA"][:3],
        PARTS["mountA"][3:],
        {"linear_scale": 1.0, "angular_scale": 1.0},
    )
    doc = {
        "tolerance": {"default_translation_m": 0.01, "default_rotation_rad": 0.0035},
        "truth": {"mountA": "truth/mountA.truth.yaml"},
        "trials": trials,
        **extra,
    }
    path = root / "study.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _param(study: StudyInput, name: str):
    return next(p for p in study.parameters if p.name == name)


def test_every_source_kind_is_read_in_display_units(tmp_path: Path) -> None:
    study = load_input(make_study(tmp_path))
    assert [p.name for p in study.parameters] == [
        f"lidar.{k}" for k in ("x", "y", "z", "roll", "pitch", "yaw")
    ]
    assert {p.unit for p in study.parameters[:3]} == {"mm"} and {p.unit for p in study.parameters[3:]} == {
        "deg"
    }
    assert any("odometry.linear_scale is in 12 of 18 results" in n for n in study.notes)
    x, pitch = _param(study, "lidar.x"), _param(study, "lidar.pitch")
    for row in x.rows:
        assert row.value == pytest.approx(1000 * _pose(row.part, row.operator, int(row.trial))[0], abs=1e-9)
    for row in pitch.rows:  # URDF chains (mountB/C manual) compose to the written pose
        assert row.value == pytest.approx(
            math.degrees(_pose(row.part, row.operator, int(row.trial))[4]), abs=1e-9
        )
    assert x.tolerance is not None and x.tolerance.width == pytest.approx(10.0)
    assert pitch.tolerance is not None and pitch.tolerance.width == pytest.approx(math.degrees(0.0035))


def test_sensor_missing_from_the_urdfs_is_left_out(tmp_path: Path) -> None:
    import json

    path = make_study(tmp_path)
    for result in tmp_path.glob("runs/*/result.json"):
        doc = json.loads(result.read_text())
        doc["sensors"]["kinect"] = {**doc["sensors"]["lidar"], "frame_id": "kinect_depth"}
        result.write_text(json.dumps(doc))
    study = load_input(path)
    assert not [p for p in study.parameters if p.name.startswith("kinect.")]
    assert "kinect.yaw is in 12 of 18 results; left out" in study.notes


def test_yaw_across_pi_is_unwrapped(tmp_path: Path) -> None:
    yaw = _param(load_input(make_study(tmp_path)), "lidar.yaw")
    c = [r.value for r in yaw.rows if r.part == "mountC"]
    assert max(c) - min(c) < 1.0  # 3.14 rad plus offsets would wrap to about -180 deg without unwrapping
    turns = (np.mean(c) - math.degrees(3.14 + 0.002)) / 360.0
    assert turns == pytest.approx(round(turns), abs=0.01)


def test_bias_against_truth_per_operator(tmp_path: Path) -> None:
    result = grr_analyze(make_study(tmp_path))
    bias = {b.operator: b for b in result.parameter("lidar.z").bias}
    for op in OPERATORS:
        want = [1000 * (_pose("mountA", op, t)[2] - PARTS["mountA"][2]) for t in (1, 2)]
        assert bias[op].n == 2
        assert bias[op].mean == pytest.approx(np.mean(want), abs=1e-9)
        assert bias[op].sd == pytest.approx(np.std(want, ddof=1), abs=1e-9)


def test_odometry_analysed_when_every_result_has_it(tmp_path: Path) -> None:
    tol = {
        "default_translation_m": 0.01,
        "odometry.linear_scale": {"lsl": 0.99, "usl": 1.01},
        "odometry.angular_scale": {"usl": 1.05},
    }
    path = make_study(tmp_path, operators=("active", "figure8"))
    doc = yaml.safe_load(path.read_text())
    doc["tolerance"] = tol
    path.write_text(yaml.safe_dump(doc))
    study = load_input(path)
    lin, ang, yaw = (
        _param(study, n) for n in ("odometry.linear_scale", "odometry.angular_scale", "lidar.yaw")
    )
    assert (lin.unit, lin.tolerance.width if lin.tolerance else None) == ("1", pytest.approx(0.02))
    assert ang.tolerance is not None and ang.tolerance.limit == 1.05 and yaw.tolerance is None
    assert lin.truth_by_part == {"mountA": 1.0}
    assert study.notes == ()


def test_csv_study_matches_yaml_study(tmp_path: Path) -> None:
    yaml_path = make_study(tmp_path)
    doc = yaml.safe_load(yaml_path.read_text())
    truth = "truth/mountA.truth.yaml"
    lines = ["result,part,operator,trial,truth"] + [
        f"{t['result']},{t['part']},{t['operator']},{t['trial']},{truth if t['part'] == 'mountA' else ''}"
        for t in doc["trials"]
    ]
    (tmp_path / "study.csv").write_text("\n".join(lines) + "\n")
    from_csv, from_yaml = grr_analyze(tmp_path / "study.csv"), grr_analyze(yaml_path)
    assert from_csv.input_kind == "study_csv"
    for a, b in zip(from_csv.parameters, from_yaml.parameters, strict=True):
        assert a.name == b.name and a.table.variance == pytest.approx(b.table.variance)
        assert a.table.pct_tolerance is None and b.table.pct_tolerance is not None
        assert [s.mean for s in a.bias] == pytest.approx([s.mean for s in b.bias])


def _edit(path: Path, **changes: object) -> Path:
    doc = yaml.safe_load(path.read_text())
    doc.update(changes)
    path.write_text(yaml.safe_dump(doc))
    return path


def test_unknown_tolerance_key(tmp_path: Path) -> None:
    path = _edit(make_study(tmp_path), tolerance={"lidar.yaww": 0.01})
    with pytest.raises(GrrError, match=r"tolerance key\(s\) lidar.yaww match no parameter"):
        load_input(path)


def test_typo_in_study_key(tmp_path: Path) -> None:
    path = _edit(make_study(tmp_path), trails=[])
    with pytest.raises(GrrError, match=r"invalid study file .*unknown key 'trails'"):
        load_input(path)


def test_failed_result_is_refused(tmp_path: Path) -> None:
    path = make_study(tmp_path)
    result_json(tmp_path / "runs/mountB_active_2/result.json", (0, 0, 0), (0, 0, 0), status="failed")
    with pytest.raises(GrrError, match=r"mountB_active_2/result.json: calibration status is 'failed'"):
        load_input(path)


def test_missing_result_file(tmp_path: Path) -> None:
    path = make_study(tmp_path)
    (tmp_path / "runs/mountC_figure8_1/result.json").unlink()
    with pytest.raises(GrrError, match=r"result file .*mountC_figure8_1/result.json not found"):
        load_input(path)


def test_urdf_frame_behind_a_moving_joint(tmp_path: Path) -> None:
    path = _edit(make_study(tmp_path), urdf_frames={"lidar": "camera"})
    with pytest.raises(
        GrrError, match=r"frame 'camera' \(sensor lidar\) is not joined to 'base_link' by fixed"
    ):
        load_input(path)


def test_malformed_result_files(tmp_path: Path) -> None:
    path = make_study(tmp_path)
    (tmp_path / "runs/mountA_active_1/result.json").write_text(
        '{"sensors": {"lidar": {"translation_m": [1, 2]}}}'
    )
    with pytest.raises(
        GrrError, match=r"sensors.lidar has no rotation_rpy_rad|translation_m must be a list of 3"
    ):
        load_input(path)
    (tmp_path / "runs/mountA_active_1/result.json").write_text("{not json")
    with pytest.raises(GrrError, match=r"is not valid JSON"):
        load_input(path)
    (tmp_path / "manual/mountB_1.urdf").write_text("<robot><joint type='fixed'></robot>")
    result_json(tmp_path / "runs/mountA_active_1/result.json", (0.3, 0, 0.5), (0, 0, 0))
    with pytest.raises(GrrError, match=r"mountB_1.urdf is not well-formed XML"):
        load_input(path)


def test_truth_for_unknown_part(tmp_path: Path) -> None:
    path = _edit(make_study(tmp_path), truth={"mountZ": "truth/mountA.truth.yaml"})
    with pytest.raises(GrrError, match=r"truth given for unknown part\(s\) mountZ"):
        load_input(path)


def test_tolerance_option_is_refused_for_study_files(tmp_path: Path) -> None:
    with pytest.raises(GrrError, match=r"sets tolerances per parameter; drop the tolerance option"):
        grr_analyze(make_study(tmp_path), tolerance=0.01)


def test_degenerate_result_is_kept_and_noted(tmp_path: Path) -> None:
    path = make_study(tmp_path)
    result_json(
        tmp_path / "runs/mountB_active_2/result.json",
        (0.32, 0.01, 0.52),
        (0.01, 0.03, -0.02),
        status="degenerate",
    )
    study = load_input(path)
    assert [n for n in study.notes if "has status 'degenerate'" in n] == [
        f"{tmp_path / 'runs/mountB_active_2/result.json'} has status 'degenerate'"
    ]
    assert len(study.parameters) == 6
