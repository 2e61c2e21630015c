"""write_run_dir: the files of a run, refusal without --force, atomic replacement, no leftovers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import calibtool.report.plots as plots
from calibtool.errors import OutputError
from calibtool.report import write_run_dir
from calibtool.result import CalibrationResult

EXPECTED = {
    "result.json",
    "calibration.yaml",
    "sensors.urdf.xacro",
    "static_transforms.launch.py",
    "config.yaml",
    "trajectory_run_1_optimized.tum",
    "trajectory_run_1_wheel_odometry.tum",
    "report.html",
}


def test_files_of_a_run(written: tuple[CalibrationResult, Path]) -> None:
    result, run = written
    assert {p.name for p in run.iterdir()} == EXPECTED
    assert yaml.safe_load((run / "config.yaml").read_text()) == result.effective_config
    assert json.loads((run / "result.json").read_text())["status"] == "degenerate"
    assert not [p for p in run.parent.iterdir() if p.name.startswith(".")]


def test_existing_dir_is_refused_without_force(result: CalibrationResult, tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_run_dir(result, out, html=False)
    before = (out / "result.json").read_text()
    with pytest.raises(OutputError, match=r"already exists.*--force"):
        write_run_dir(result, out, html=False)
    assert (out / "result.json").read_text() == before


def test_force_replaces_the_old_run(result: CalibrationResult, tmp_path: Path) -> None:
    out = tmp_path / "nested" / "run"
    write_run_dir(result, out, html=False)
    (out / "stale.txt").write_text("from the old run")
    write_run_dir(result, out, force=True, html=False)
    assert not (out / "stale.txt").exists()
    assert (out / "result.json").is_file() and not (out / "report.html").exists()
    assert [p.name for p in out.parent.iterdir()] == ["run"]


def _explode(_: CalibrationResult) -> bytes:
    raise RuntimeError("plotting failed midway")


def test_failure_midway_leaves_nothing(result: CalibrationResult, tmp_path: Path, monkeypatch) -> None:
    key, caption, _ = plots.FIGURES[3]
    monkeypatch.setattr(plots, "FIGURES", (*plots.FIGURES[:3], (key, caption, _explode)))
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="plotting failed midway"):
        write_run_dir(result, out)
    assert list(tmp_path.iterdir()) == []


def test_failure_with_force_keeps_the_old_run(result: CalibrationResult, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "run"
    write_run_dir(result, out, html=False)
    names = sorted(p.name for p in out.iterdir())
    monkeypatch.setattr("calibtool.report.run_dir.report_html", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        write_run_dir(result, out, force=True)
    assert sorted(p.name for p in out.iterdir()) == names
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_force_never_replaces_a_foreign_directory(result: CalibrationResult, tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("precious")
    with pytest.raises(OutputError, match="not a calibtool run directory"):
        write_run_dir(result, tmp_path, force=True, html=False)
    assert (tmp_path / "notes.txt").read_text() == "precious"
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a directory"):
        write_run_dir(result, tmp_path / "file", force=True, html=False)


def test_unwritable_parent_is_an_output_error(result: CalibrationResult, tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a directory is needed")
    with pytest.raises(OutputError, match="cannot create the run directory"):
        write_run_dir(result, blocker / "run", html=False)
