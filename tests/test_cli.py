"""The command line: every command runs, bad input gives one line and a non-zero exit, no traceback."""

from pathlib import Path

from typer.testing import CliRunner

from calibtool.cli import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


def test_version_reports_native_dependencies():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0, res.output
    for mod in ("rosbags", "gtsam", "open3d", "kiss_icp"):
        assert mod in res.output


def test_config_dump_defaults_and_file():
    res = runner.invoke(app, ["config", "dump"])
    assert res.exit_code == 0
    assert "base_frame: base_link" in res.output
    res = runner.invoke(app, ["config", "dump", "--config", str(ROOT / "configs" / "jeeves.yaml")])
    assert res.exit_code == 0
    assert "kinect_depth_optical_frame" in res.output


def test_config_check_rejects_a_typo_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot:\n  base_frme: base_link\n")
    res = runner.invoke(app, ["config", "check", str(bad)])
    assert res.exit_code == 2
    assert "unknown key 'robot.base_frme'" in res.output
    assert "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
