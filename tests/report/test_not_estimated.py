"""Parameters held at the guess: the reason travels through result.json, the summary and the report."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from calibtool.report.html import _status_section
from calibtool.result import Observability, load_result, result_summary_text, result_to_json_dict
from calibtool.result.json_io import dumps_json

from .conftest import make_result

WHY = "a horizontal 2D scan sees no height or tilt"


def _held_result():
    result = make_result()
    s = result.sensors["lidar"]
    observable = {**s.observable, "z": "not_estimated", "roll": "not_estimated", "pitch": "not_estimated"}
    held = replace(
        s, type="laser2d", observable=observable, not_estimated=dict.fromkeys(("z", "roll", "pitch"), WHY)
    )
    return replace(result, sensors={**result.sensors, "lidar": held})


def test_the_reason_round_trips_through_result_json(tmp_path: Path) -> None:
    result = _held_result()
    path = tmp_path / "result.json"
    path.write_text(dumps_json(result_to_json_dict(result)))
    back = load_result(path).sensors["lidar"]
    assert back.not_estimated == dict.fromkeys(("z", "roll", "pitch"), WHY)
    assert back.observable["roll"] is Observability.NOT_ESTIMATED


def test_summary_and_report_give_the_reason() -> None:
    result = _held_result()
    text = result_summary_text(result)
    assert text.count(f"not_estimated ({WHY})") == 3
    html = _status_section(result)
    assert "Parameters not estimated: <code>lidar.z, lidar.roll, lidar.pitch</code>" in html and WHY in html
    plain = make_result()
    assert "not_estimated" not in result_summary_text(plain) and "not estimated" not in _status_section(plain)


def test_a_reason_for_an_unknown_parameter_is_refused() -> None:
    s = make_result().sensors["lidar"]
    with pytest.raises(ValueError, match="not_estimated: unknown parameters"):
        replace(s, not_estimated={"height": WHY})
