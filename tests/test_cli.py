"""The command line: every command runs, bad input gives one line and a non-zero exit, no traceback."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from calibtool.cli import app
from calibtool.errors import EXIT_DEGENERATE, EXIT_FAILED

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
DEPLOYABLE = ("calibration.yaml", "sensors.urdf.xacro", "static_transforms.launch.py")


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    """`solve` on the straight-line sample log, degenerate on purpose (x, y of every sensor unseen)."""
    out = tmp_path_factory.mktemp("straight") / "run"
    return runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(out), "--no-html", "-q"]), out


@pytest.fixture(scope="module")
def fig8_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig8") / "run"
    return runner.invoke(app, ["solve", str(SAMPLE), "--out", str(out), "--no-html", "-q"]), out


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory):
    """`solve --json` with one LM iteration allowed: the solve cannot converge, status 'failed'."""
    tmp = tmp_path_factory.mktemp("failed")
    cfg = tmp / "one_iteration.yaml"
    cfg.write_text("solver:\n  optimizer:\n    max_iterations: 1\n")
    out = tmp / "run"
    args = ["solve", str(STRAIGHT), "--config", str(cfg), "--out", str(out), "--json", "-q"]
    return runner.invoke(app, args), out


def test_solve_and_compare_end_to_end(straight_run):
    res, out = straight_run
    assert res.exit_code == EXIT_DEGENERATE == 6, res.output
    assert "calibration (degenerate)" in res.output and "re05.z" in res.output
    assert (out / "result.json").is_file() and not (out / "report.html").exists()
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(out), "-q"])
    assert res.exit_code == 5 and "--force" in res.output
    res = runner.invoke(app, ["compare", "--json", str(out), f"{STRAIGHT}.truth.yaml"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert {p["parameter"] for p in data["parameters"]} >= {"re05.x", "kinect.yaw", "odometry.linear_scale"}


def test_degenerate_summary_says_what_is_held_and_what_it_means(straight_run):
    res, _ = straight_run
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("degenerate: ") and "re05 x, y" in last
    assert "not determined by this data, held at the initial guess in calibration.yaml" in last
    assert "record a log that determines them" in last


def test_degenerate_deployables_hold_undetermined_parameters_at_the_tf_static_guess(straight_run):
    """calibration.yaml, URDF and launch file: unseen x, y at the log's /tf_static guess (the truth
    file's `nominal`), determined parameters at the estimate; result.json keeps the estimate."""
    _, out = straight_run
    from calibtool.geometry import vec6_from_T
    from calibtool.result import load_calibration, load_result

    assert all((out / f).is_file() for f in DEPLOYABLE)
    result = load_result(out)
    deployment = json.loads((out / "result.json").read_text())["deployment"]
    held = deployment["held_at_initial_guess"]
    assert held and all(set(v) >= {"x", "y"} for k, v in held.items() if k != "odometry")
    nominal = load_calibration(f"{STRAIGHT}.truth.yaml").nominal
    assert nominal is not None
    cal = load_calibration(out / "calibration.yaml")
    raw = yaml.safe_load((out / "calibration.yaml").read_text())
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    for name, s in result.sensors.items():
        assert raw["sensors"][name]["held_at_initial_guess"] == list(held[name])
        deployed = vec6_from_T(cal.sensors[name].T_base_sensor)
        guess, estimate = vec6_from_T(nominal[name].T_base_sensor), vec6_from_T(s.T_base_sensor)
        for k, p in enumerate(names):
            want = guess[k] if p in held[name] else estimate[k]
            assert abs(deployed[k] - want) < 1e-9, (name, p)
        assert np.abs(estimate[:2] - guess[:2]).max() > 1e-3, name  # the estimate drifted; files did not
    urdf = (out / "sensors.urdf.xacro").read_text()
    launch = (out / "static_transforms.launch.py").read_text()
    for name in result.sensors:
        marked = f"{', '.join(held[name])} held at the initial guess"
        assert f"sensor {name}: {marked}" in urdf and f"# {marked}" in launch
    if "odometry" in held:
        assert result.odometry is not None
        for p in held["odometry"]:
            assert cal.odometry is not None and cal.odometry.params[p] == result.odometry.initial_params[p]


@pytest.fixture(scope="module")
def fig8_tight_wheels_run(tmp_path_factory):
    """The figure-eight with wheel-scale tolerances of 0.1 %: more than its 35 s determine."""
    tmp = tmp_path_factory.mktemp("fig8_tight")
    cfg = tmp / "wheels.yaml"
    cfg.write_text(
        "solver:\n  observability:\n    tolerances:\n"
        "      odometry_scale: 0.001\n      odometry_curvature_radpm: 0.001\n"
    )
    out = tmp / "run"
    args = ["solve", str(SAMPLE), "--config", str(cfg), "--out", str(out), "--no-html", "-q"]
    return runner.invoke(app, args), out


def test_ok_solve_exits_0_and_deploys_the_estimate(fig8_run):
    res, out = fig8_run
    assert res.exit_code == 0, res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("ok: every parameter determined by this data within its tolerance")
    assert "  map: re05 scan-to-map residual median " in res.output  # before -> after, per sensor
    assert all((out / f).is_file() for f in DEPLOYABLE)
    text = (out / "calibration.yaml").read_text()
    assert "held_at_initial_guess" not in text and "weak" not in text


def test_a_weak_parameter_makes_the_solve_degenerate_and_is_deployed_marked(fig8_tight_wheels_run):
    """Wheel scales wanted to 0.1 %, which 35 s of figure-eight do not give: exit 6, the scales
    deployed at their estimate and marked weak, nothing held at the guess."""
    res, out = fig8_tight_wheels_run
    assert res.exit_code == EXIT_DEGENERATE == 6, res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("degenerate: every parameter determined by this data, but some only weakly")
    assert "weak (deployed at the estimate, marked weak): odometry linear_scale" in last
    assert all((out / f).is_file() for f in DEPLOYABLE)
    cal = yaml.safe_load((out / "calibration.yaml").read_text())
    assert "linear_scale" in cal["odometry"]["weak"] and "held_at_initial_guess" not in str(cal)
    data = json.loads((out / "result.json").read_text())
    assert data["status"] == "degenerate"
    assert data["odometry"]["params"]["linear_scale"] == cal["odometry"]["params"]["linear_scale"]


def test_failed_solve_exits_7_and_writes_no_deployable_files(failed_run):
    res, out = failed_run
    assert res.exit_code == EXIT_FAILED == 7, res.output
    data = json.loads(res.output)
    assert data["status"] == "failed" and data["deployment"]["files"] == []
    assert "do not deploy" in data["deployment"]["reason"]
    assert not any((out / f).exists() for f in DEPLOYABLE)
    assert json.loads((out / "result.json").read_text())["status"] == "failed"
    html = (out / "report.html").read_text()
    assert "Status: failed" in html and "no deployable files were written" in html
    assert any("did not converge" in n for n in data["notes"])


def test_solve_help_documents_the_exit_codes():
    res = runner.invoke(app, ["solve", "--help"], terminal_width=200)
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    assert f"{EXIT_DEGENERATE} degenerate" in text and f"{EXIT_FAILED} failed" in text
    assert "0 ok" in text


def test_solve_rejects_a_config_typo_before_reading(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("solver:\n  optimiser: {}\n")
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--config", str(cfg), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "unknown key 'solver.optimiser'" in res.output
    assert not (tmp_path / "r").exists()


def test_solve_jobs_default_to_the_cores_and_zero_is_refused(tmp_path, monkeypatch):
    import calibtool.pipeline.solve as solve_mod
    from calibtool.errors import LogError

    seen = []

    def stop(logs, cfg, **kw):  # type: ignore[no-untyped-def]
        seen.append(kw["jobs"])
        raise LogError("stopped before reading")

    monkeypatch.setattr(solve_mod, "solve_logs", stop)
    for extra in ([], ["--jobs", "3"]):
        res = runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(tmp_path / "r"), "-q", *extra])
        assert res.exit_code == 3 and "stopped before reading" in res.output
    assert seen == [os.cpu_count() or 1, 3]
    res = runner.invoke(app, ["solve", str(STRAIGHT), "--out", str(tmp_path / "r"), "--jobs", "0"])
    assert res.exit_code == 2 and "--jobs" in res.output
