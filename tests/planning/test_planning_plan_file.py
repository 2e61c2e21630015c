"""PLAN.yaml: round trip, atomic writing, one-line errors for malformed and inconsistent plans."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

from calibtool.errors import ConfigError, OutputError
from calibtool.planning.plan_file import (
    PlanFile,
    SigmaSet,
    dump_plan,
    is_plan_mapping,
    plan_from_mapping,
    read_plan_file,
    write_plan_file,
)


def test_round_trip_is_exact_and_replaces_atomically(tmp_path: Path, plans):
    plan = plan_from_mapping(plans.plan())
    path = tmp_path / "PLAN.yaml"
    path.write_text("old\n")
    assert write_plan_file(path, plan) == path
    assert read_plan_file(path) == plan
    assert [p.name for p in tmp_path.iterdir()] == ["PLAN.yaml"]  # no temporary file left
    text = path.read_text(encoding="utf-8")
    assert text.startswith("schema_version: 1\n") and "spin +90°" in text
    assert is_plan_mapping(yaml.safe_load(text))
    conv = plan_from_mapping(plans.converged())
    write_plan_file(path, conv)
    assert read_plan_file(path) == conv and conv.duration_s == 0.0
    with pytest.raises(OutputError, match="cannot write plan file"):
        write_plan_file(tmp_path / "missing_dir" / "PLAN.yaml", plan)


def test_sigma_labels_follow_data_sigma(plans):
    plan = plan_from_mapping(plans.plan())
    labels = plan.current.labels()
    assert labels["kinect.time_offset_s"] == 0.004 and labels["odometry.angular_scale"] == 0.004
    assert "re05.time_offset_s" not in labels and len(labels) == 7 + 6 + 2
    assert SigmaSet(sensors={}).labels() == {}


def test_a_plan_is_the_motion_simulate_drives_and_a_converged_one_drives_nothing(plans):
    plan = plan_from_mapping(plans.plan())
    m = plan.motion_spec("p")
    assert m.limits == plan.limits and len(m.primitives or []) == 2
    conv = plan_from_mapping(plans.converged())
    with pytest.raises(ConfigError, match="status converged: it drives nothing"):
        conv.motion_spec()


def _mutated(path: str, value: Any, base: dict[str, Any]) -> dict[str, Any]:
    d = copy.deepcopy(base)
    *keys, last = path.split(".")
    node = d
    for k in keys:
        node = node[int(k)] if isinstance(node, list) else node[k]
    key: Any = int(last) if isinstance(node, list) else last
    if value is _DROP:
        del node[key]
    else:
        node[key] = value
    return d


_DROP = object()


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("schema_version", 2, "schema_version 2; this calibtool reads schema_version 1"),
        ("schema_version", _DROP, "schema_version None"),
        ("statuss", "plan", "unknown key 'statuss'"),
        ("status", "done", "'status': Input should be 'plan', 'converged' or 'no_gain'"),
        ("limits.a_max_mps2", _DROP, "'limits.a_max_mps2': Field required"),
        ("start.frame", "map", "'start.frame'"),
        ("current.sensors.kinect.sigma.yaw", _DROP, "missing: yaw"),
        ("current.sensors.kinect.sigma.yaww", 0.1, "unknown: yaww"),
        ("predicted.odometry.sigma.linear_scale", -1.0, "greater than or equal to 0"),
        ("cost", "best", "'cost'"),
        ("tolerances", {"kinect.y": 0.0}, "greater than 0"),
        ("duration_s", 1.0, "differs from the primitives'"),
        ("primitives.0.spin.angle_rad", 0.0, "angle_rad must be finite and non-zero"),
        ("schedule.1.1", 0.49, "acceleration"),
        ("steps.0.end_s", 100.0, "must not decrease"),
        ("steps", [], "a plan needs primitives, schedule and steps"),
    ],
)
def test_malformed_plans_are_one_line_config_errors(path: str, value: Any, match: str, plans):
    with pytest.raises(ConfigError, match=match) as err:
        plan_from_mapping(_mutated(path, value, plans.plan()), "PLAN.yaml")
    assert "\n" not in str(err.value) and "PLAN.yaml" in str(err.value)


def test_a_converged_plan_with_a_drive_is_refused(plans):
    with pytest.raises(ConfigError, match="a converged plan drives nothing: primitives"):
        plan_from_mapping(_mutated("primitives", [{"spin": {"angle_rad": 1.0}}], plans.converged()))
    with pytest.raises(ConfigError, match="duration_s"):
        plan_from_mapping(_mutated("duration_s", 3.0, plans.converged()))


def test_unreadable_files(tmp_path: Path):
    with pytest.raises(ConfigError, match="not found"):
        read_plan_file(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_plan_file(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping at top level, found list"):
        read_plan_file(bad)
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="UTF-8"):
        read_plan_file(bad)


def test_dump_is_plain_yaml(plans):
    text = dump_plan(PlanFile.model_validate(plans.plan()))
    assert "!!python" not in text and yaml.safe_load(text)["steps"][1]["primitive"] == "arc r=1.0 m left 90°"
