"""What the deployable files hold: held parameters at the initial guess, weak ones marked, none if failed."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from calibtool.report import write_run_dir
from calibtool.report.deploy import DEPLOYABLE_FILES, plan_deployment, undetermined
from calibtool.result import CalibrationResult, Observability, ResultStatus, load_result

from .conftest import make_result


def _with_prior_decided(result: CalibrationResult) -> CalibrationResult:
    """The sample result with kinect.x and odometry.angular_scale decided by their priors."""
    assert result.odometry is not None
    odometry = replace(result.odometry, initial_params={"linear_scale": 1.0, "angular_scale": 1.0})
    return replace(result, odometry=odometry, decided_by_prior=("kinect.x", "odometry.angular_scale"))


def test_undetermined_is_unobservable_or_decided_by_the_prior() -> None:
    result = make_result()
    assert undetermined(result) == {"lidar": ("z",)}
    assert undetermined(_with_prior_decided(result)) == {
        "lidar": ("z",),
        "kinect": ("x",),
        "odometry": ("angular_scale",),
    }


def test_held_parameters_take_the_initial_guess_and_the_others_the_estimate() -> None:
    result = _with_prior_decided(make_result())
    dep = plan_deployment(result)
    assert dep.result is not None and dep.files == DEPLOYABLE_FILES
    assert dep.held == {"lidar": ("z",), "kinect": ("x",), "odometry": ("angular_scale",)}
    assert dep.weak == {"lidar": ("yaw",)}
    for name, held in (("lidar", 2), ("kinect", 0)):
        est, out = result.sensors[name], dep.result.sensors[name]
        want = est.vec6.copy()
        want[held] = est.initial_vec6[held]
        assert np.allclose(out.vec6, want, rtol=0, atol=1e-12), name
        assert not np.allclose(out.vec6, est.vec6, rtol=0, atol=1e-6), name  # it did change
    assert dep.result.odometry is not None and result.odometry is not None
    assert dep.result.odometry.params == {"linear_scale": 1.0123, "angular_scale": 1.0}
    assert "degenerate: lidar z; kinect x; odometry angular_scale not determined" in dep.reason
    assert "weak (deployed at the estimate, marked weak): lidar yaw" in dep.reason


def test_run_files_mark_held_and_weak_parameters(tmp_path: Path) -> None:
    result = _with_prior_decided(make_result())
    run = write_run_dir(result, tmp_path / "run", html=True)
    cal = yaml.safe_load((run / "calibration.yaml").read_text())
    assert cal["sensors"]["lidar"]["held_at_initial_guess"] == ["z"]
    assert cal["sensors"]["lidar"]["weak"] == ["yaw"]
    assert cal["sensors"]["kinect"]["held_at_initial_guess"] == ["x"]
    assert cal["sensors"]["kinect"]["translation_m"][0] == -0.21  # the initial guess, exactly
    assert cal["odometry"]["held_at_initial_guess"] == ["angular_scale"]
    assert cal["odometry"]["params"]["angular_scale"] == 1.0
    assert (
        "# held at the initial guess, not determined by the data: lidar z; kinect x"
        in (run / "calibration.yaml").read_text()
    )
    urdf = (run / "sensors.urdf.xacro").read_text()
    assert "<!-- sensor lidar: z held at the initial guess" in urdf
    assert "<!-- sensor lidar: yaw weak" in urdf and "<!-- sensor kinect: x held" in urdf
    launch = (run / "static_transforms.launch.py").read_text()
    assert "# z held at the initial guess" in launch and "# x held at the initial guess" in launch
    compile(launch, "static_transforms.launch.py", "exec")
    data = json.loads((run / "result.json").read_text())
    assert data["sensors"]["lidar"]["translation_m"][2] == 0.85  # result.json keeps the estimate
    assert data["deployment"]["held_at_initial_guess"] == {
        "lidar": ["z"],
        "kinect": ["x"],
        "odometry": ["angular_scale"],
    }
    assert data["deployment"]["files"] == list(DEPLOYABLE_FILES)
    assert "degenerate: lidar z" in (run / "report.html").read_text()
    back = load_result(run)
    assert back.decided_by_prior == result.decided_by_prior
    assert back.odometry is not None and back.odometry.initial_params == {
        "linear_scale": 1.0,
        "angular_scale": 1.0,
    }


def test_an_ok_result_deploys_its_estimate_unmarked(tmp_path: Path) -> None:
    r = make_result()
    sensors = {
        k: replace(s, observable={p: Observability.OBSERVABLE for p in s.observable})
        for k, s in r.sensors.items()
    }
    r = replace(r, status=ResultStatus.OK, sensors=sensors)
    dep = plan_deployment(r)
    assert dep.held == {} and dep.weak == {} and dep.reason.startswith("ok: ")
    run = write_run_dir(r, tmp_path / "run", html=False)
    text = (run / "calibration.yaml").read_text()
    assert "held_at_initial_guess" not in text and "weak" not in text
    cal = yaml.safe_load(text)
    assert cal["sensors"]["lidar"]["translation_m"] == [0.31234567891, -0.0123, 0.85]
    assert "held at" not in (run / "sensors.urdf.xacro").read_text()


def test_a_failed_result_writes_no_deployable_files(tmp_path: Path) -> None:
    r = replace(make_result(), status=ResultStatus.FAILED)
    dep = plan_deployment(r)
    assert dep.result is None and dep.files == ()
    run = write_run_dir(r, tmp_path / "run", html=True)
    names = {p.name for p in run.iterdir()}
    assert names.isdisjoint(DEPLOYABLE_FILES)
    assert {"result.json", "report.html", "config.yaml"} <= names
    data = json.loads((run / "result.json").read_text())
    assert data["status"] == "failed" and data["deployment"]["files"] == []
    assert "no deployable files" in data["deployment"]["reason"]
    html = (run / "report.html").read_text()
    assert "Status: failed" in html and "no deployable files were written" in html


def test_holding_odometry_needs_its_initial_values() -> None:
    r = replace(make_result(), decided_by_prior=("odometry.linear_scale",))
    with pytest.raises(ValueError, match="initial values"):
        plan_deployment(r)
