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


GRR_AIAG = ROOT.parent / "shared" / "data" / "grr" / "grr_aiag_msa4.csv"


def test_grr_report_writes_a_report_and_refuses_to_overwrite(tmp_path):
    if not GRR_AIAG.is_file():
        import pytest

        pytest.skip(f"published Gauge R&R data not found at {GRR_AIAG}")
    out = tmp_path / "grr"
    res = runner.invoke(
        app, ["grr", "report", str(GRR_AIAG), "--out", str(out), "--tolerance", "8", "--json"]
    )
    assert res.exit_code == 0, res.output
    import json

    summary = json.loads(res.output)
    row = summary["parameters"][0]
    assert row["parameter"] == "value"
    assert (out / "grr.json").is_file() and (out / "grr.html").is_file()
    res = runner.invoke(app, ["grr", "report", str(GRR_AIAG), "--out", str(out)])
    assert res.exit_code != 0
    assert "--force" in res.output and "Traceback" not in res.output


def test_grr_report_bad_csv_is_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("part,operator,trial,value\n1,A,1,abc\n1,A,2,0.2\n")
    res = runner.invoke(app, ["grr", "report", str(bad), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert res.output.startswith("error: ") and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


SAMPLE = ROOT / "sample_logs" / "jeeves_room_fig8"
BAGS = ROOT.parent / "shared" / "data" / "bags"


def test_inspect_sample_log_text_and_json():
    res = runner.invoke(app, ["inspect", str(SAMPLE)])
    assert res.exit_code == 0, res.output
    assert "/kinect/depth/points" in res.output and "kinect_depth_optical_frame" in res.output
    res = runner.invoke(app, ["inspect", "--json", str(SAMPLE)])
    assert res.exit_code == 0, res.output
    import json

    data = json.loads(res.output)
    assert data["missing"] == []
    assert {t["topic"] for t in data["topics"]} >= {"/odom", "/re05/points", "/tf_static"}


def test_inspect_refuses_garbage_and_missing_files_in_one_line(tmp_path):
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"\x00not a bag at all" * 64)
    for path in (garbage, tmp_path / "does_not_exist.mcap"):
        res = runner.invoke(app, ["inspect", str(path)])
        assert res.exit_code == 3, res.output
        assert res.output.startswith("error: ") and len(res.output.strip().splitlines()) == 1
    assert garbage.read_bytes() == b"\x00not a bag at all" * 64


def test_inspect_reports_what_a_calibration_lacks():
    bag = BAGS / "robot_localization__test2.bag"
    if not bag.is_file():
        import pytest

        pytest.skip(f"third-party bag not found at {bag}")
    res = runner.invoke(app, ["inspect", "--json", str(bag)])
    assert res.exit_code == 0, res.output
    import json

    missing = " ".join(json.loads(res.output)["missing"])
    assert "PointCloud2" in missing


STRAIGHT = ROOT / "sample_logs" / "jeeves_room_straight"


def test_solve_and_compare_end_to_end(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(out), "--no-html", "-q"])
    assert res.exit_code == 0, res.output
    assert "calibration (degenerate)" in res.output and "re05.z" in res.output
    assert (out / "result.json").is_file() and not (out / "report.html").exists()
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(out), "-q"])
    assert res.exit_code == 5 and "--force" in res.output
    res = runner.invoke(app, ["compare", "--json", str(out), f"{STRAIGHT}.truth.yaml"])
    assert res.exit_code == 0, res.output
    import json

    data = json.loads(res.output)
    assert {p["parameter"] for p in data["parameters"]} >= {"re05.x", "kinect.yaw", "odometry.linear_scale"}


def test_solve_rejects_a_config_typo_before_reading(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("solver:\n  optimiser: {}\n")
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--config", str(cfg), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "unknown key 'solver.optimiser'" in res.output
    assert not (tmp_path / "r").exists()
