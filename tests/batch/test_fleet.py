"""The fleet's files from synthetic result.json files: drift flags, fleet.csv, the Gauge R&R study."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calibtool.batch.drift import Recording, Sample, fleet_report
from calibtool.batch.job import JobOutcome
from calibtool.batch.manifest import Job
from calibtool.batch.run import run_batch
from calibtool.config import CalibConfig
from calibtool.geometry import T_from_xyz_rpy
from calibtool.grr.study import assemble, parse_study_yaml
from calibtool.model import SensorType
from calibtool.result import (
    CalibrationResult,
    OdometryEstimate,
    ResultStatus,
    SensorEstimate,
    dumps_json,
    result_to_json_dict,
)

TOL_M = CalibConfig().solver.observability.tolerances.translation_m


def _result(x_m: float, yaw_rad: float, sigma_m: float, status: str, yaw_verdict: str) -> CalibrationResult:
    T = T_from_xyz_rpy([x_m, 0.0, 0.5], [0.0, 0.0, yaw_rad])
    sig = [sigma_m] * 3 + [1e-4] * 3 + [1e-4]
    sensor = SensorEstimate(
        name="lidar",
        frame_id="lidar_link",
        parent_frame="base_link",
        topic="/points",
        type=SensorType.LIDAR,
        T_base_sensor=T,
        covariance=np.diag(np.square(sig)),
        observable={p: "observable" for p in ("x", "y", "z", "roll", "pitch")} | {"yaw": yaw_verdict},
        T_base_sensor_initial=T,
    )
    odom = OdometryEstimate(
        "twist_scale",
        {"linear_scale": 1.0, "angular_scale": 1.0},
        np.diag([1e-8, 1e-8]),
        observable={"linear_scale": "observable", "angular_scale": "observable"},
    )
    return CalibrationResult(
        status=ResultStatus(status),
        base_frame="base_link",
        sensors={"lidar": sensor},
        odometry=odom,
        effective_config=CalibConfig().model_dump(mode="json"),
    )


# robot -> recordings (recorded, x m, yaw rad, sigma m, status, yaw verdict); "error" has no result
FLEET: dict[str, list[tuple[str, float, float, float, str, str]]] = {
    "moved": [
        ("2024-01-01", 0.100, 0.0, 0.001, "ok", "observable"),
        ("2024-02-01", 0.1005, 0.0, 0.001, "ok", "observable"),
        ("2024-03-01", 0.120, 0.0, 0.001, "ok", "observable"),
    ],
    "steady": [
        ("2024-01-01", 0.100, 0.0, 0.001, "ok", "observable"),
        ("2024-03-01", 0.102, 0.0, 0.001, "ok", "observable"),
    ],
    "noisy": [  # 8 mm is beyond the 5 mm tolerance but within 3 combined sigmas (12.7 mm)
        ("2024-01-01", 0.100, 0.0, 0.003, "ok", "observable"),
        ("2024-03-01", 0.108, 0.0, 0.003, "ok", "observable"),
    ],
    "wrapped": [  # yaw across +-pi: a change of 0.0006 rad, not 2 pi
        ("2024-01-01", 0.100, math.pi - 0.0003, 0.001, "ok", "observable"),
        ("2024-03-01", 0.100, -math.pi + 0.0003, 0.001, "ok", "observable"),
    ],
    "degen": [
        ("2024-01-01", 0.100, 0.0, 0.001, "ok", "observable"),
        ("2024-03-01", 0.100, 0.0, 0.001, "degenerate", "unobservable"),
    ],
    "broken": [
        ("2024-01-01", 0.100, 0.0, 0.001, "ok", "observable"),
        ("2024-03-01", 0.0, 0.0, 0.0, "error", ""),
    ],
}


class _Synthetic:
    """A backend handing back prepared outcomes (synthetic run directories) instead of solving."""

    kind = "synthetic"
    workers = 2
    threads_per_job = 1

    def __init__(self, outcomes: dict[str, JobOutcome]) -> None:
        self.outcomes = outcomes

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Any:
        for i, t in reversed(list(enumerate(tasks))):  # completion order differs from manifest order
            yield i, self.outcomes[t.name]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Job]]:
    base = tmp_path_factory.mktemp("fleet")
    log = base / "log.mcap"
    log.write_bytes(b"fake")
    jobs, outcomes = [], {}
    for robot, recs in FLEET.items():
        for when, x, yaw, sigma, status, verdict in recs:
            name = f"{robot}_{when}"
            jobs.append(Job(name, robot, datetime.fromisoformat(when), (log,), None, "g1", name))
            if status == "error":
                outcomes[name] = JobOutcome(
                    name, "error", 3, "log.mcap: no intact message", 0.1, None, "w", "k"
                )
                continue
            run = base / "made" / name
            run.mkdir(parents=True)
            (run / "result.json").write_text(
                dumps_json(result_to_json_dict(_result(x, yaw, sigma, status, verdict)))
            )
            outcomes[name] = JobOutcome(name, status, 0, "", 1.0, str(run / "result.json"), "w", "k")
    out = base / "out"
    run_batch(jobs, out, _Synthetic(outcomes), grr_study_path=out / "study.yaml")
    return out, jobs


def _flags(out: Path) -> dict[str, list[tuple[str, str | None]]]:
    report = json.loads((out / "fleet.json").read_text())
    return {r: [(f["flag"], f["parameter"]) for f in v["flags"]] for r, v in report["robots"].items()}


def test_a_moved_robot_is_flagged_on_the_parameter_that_moved_and_since_its_last_ok(fleet):
    out, _ = fleet
    report = json.loads((out / "fleet.json").read_text())
    flags = report["robots"]["moved"]["flags"]
    assert [(f["flag"], f["parameter"]) for f in flags] == [("re-calibrate", "lidar.x")]
    f = flags[0]
    assert f["change"] == pytest.approx(0.0195) and f["sigma"] == pytest.approx(math.sqrt(2) * 0.001)
    assert f["since"] == "2024-02-01T00:00:00" and f["tolerance"] == TOL_M
    assert report["flagged"] == ["broken", "degen", "moved"]


def test_unmoved_noisy_and_wrapped_robots_are_not_flagged(fleet):
    flags = _flags(fleet[0])
    assert flags["steady"] == [] and flags["noisy"] == [] and flags["wrapped"] == []


def test_degenerate_and_failed_latest_jobs_are_flagged(fleet):
    out, _ = fleet
    report = json.loads((out / "fleet.json").read_text())
    degen = report["robots"]["degen"]["flags"]
    assert [(f["flag"], f["parameter"]) for f in degen] == [("record a better drive", "lidar.yaw")]
    assert "calibtool plan-next" in degen[0]["hint"]
    broken = report["robots"]["broken"]["flags"]
    assert [(f["flag"], f["parameter"]) for f in broken] == [("failed", None)]
    assert broken[0]["reason"] == "log.mcap: no intact message"


def test_history_and_fleet_table_hold_every_job_in_manifest_order(fleet):
    out, jobs = fleet
    report = json.loads((out / "fleet.json").read_text())
    hist = report["robots"]["moved"]["parameters"]["lidar.x"]["history"]
    assert hist["value"] == pytest.approx([0.100, 0.1005, 0.120])
    assert hist["recorded"] == ["2024-01-01T00:00:00", "2024-02-01T00:00:00", "2024-03-01T00:00:00"]
    assert hist["sigma"] == pytest.approx([0.001] * 3) and hist["status"] == ["ok"] * 3
    rows = list(csv.DictReader((out / "fleet.csv").open()))
    assert [r["job"] for r in rows] == [j.name for j in jobs]
    moved = rows[2]
    assert float(moved["lidar.x"]) == pytest.approx(0.120) and float(moved["lidar.x.sigma"]) == pytest.approx(
        0.001
    )
    assert moved["lidar.yaw.verdict"] == "observable" and moved["odometry.linear_scale"] == "1.0"
    assert rows[-1]["status"] == "error" and rows[-1]["lidar.x"] == ""
    batch = json.loads((out / "batch.json").read_text())
    assert [j["name"] for j in batch["jobs"]] == [j.name for j in jobs]
    assert batch["counts"] == {"total": len(jobs), "done": len(jobs), "failed": 1, "skipped": 0}
    html = (out / "fleet.html").read_text()
    assert html.count("data:image/png;base64,") == len(FLEET) and "re-calibrate" in html


def test_grr_study_file_is_what_grr_report_reads(fleet):
    out, jobs = fleet
    study = yaml.safe_load((out / "study.yaml").read_text())
    with_result = [j for j in jobs if FLEET[j.robot][0] and not j.name.startswith("broken_2024-03")]
    assert len(study["trials"]) == len(with_result)
    assert {t["part"] for t in study["trials"]} == set(FLEET)
    loaded = assemble(parse_study_yaml(out / "study.yaml"), "study_yaml")
    assert "lidar.x" in {p.name for p in loaded.parameters}


def test_drift_rule_uses_the_last_ok_before_the_current_and_ignores_failed_ones():
    def rec(day: int, value: float, status: str) -> Recording:
        params = {"s.x": Sample(value, 0.001, "observable", 0.005, "m")} if status != "error" else {}
        return Recording(f"j{day}", "r", datetime(2024, 1, day), status, params=params)

    # the degenerate one at day 2 is not a reference; the error at day 4 is not the current
    recs = [rec(1, 0.0, "ok"), rec(2, 0.5, "degenerate"), rec(3, 0.03, "ok"), rec(4, 0.0, "error")]
    robot = fleet_report(recs)["robots"]["r"]
    assert robot["comparison"] == {
        "current": "j3",
        "reference": "j1",
        "changes": {"s.x": pytest.approx({"change": 0.03, "sigma": math.sqrt(2) * 0.001})},
    }
    assert [f["flag"] for f in robot["flags"]] == ["failed", "re-calibrate"]


class _Interrupted(_Synthetic):
    """Hands back the first outcome, then Ctrl-C."""

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Any:
        yield 0, self.outcomes[tasks[0].name]
        raise KeyboardInterrupt


def test_an_interrupted_batch_writes_batch_json_with_the_unfinished_jobs_marked(tmp_path):
    log = tmp_path / "log.mcap"
    log.write_bytes(b"fake")
    jobs = [Job(f"j{k}", "r", datetime(2024, 1, 1 + k), (log,), None, None, f"row {k}") for k in range(3)]
    first = JobOutcome("j0", "error", 3, "bad log", 0.1, None, "w", "k")
    with pytest.raises(KeyboardInterrupt):
        run_batch(jobs, tmp_path / "out", _Interrupted({"j0": first}))
    batch = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert [(j["name"], j["status"]) for j in batch["jobs"]] == [
        ("j0", "error"),
        ("j1", "interrupted"),
        ("j2", "interrupted"),
    ]
    assert not (tmp_path / "out" / "fleet.json").exists()
