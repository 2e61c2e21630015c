"""Manifests: CSV, YAML, a directory or glob of logs; every bad row is one line naming row and fix."""

from __future__ import annotations

import os
from datetime import datetime
from pathlib import Path

import pytest

from calibtool.batch.manifest import read_manifest
from calibtool.errors import BatchError


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    """Fake logs (content is not read by the manifest): two MCAP files and a rosbag2 directory."""
    d = tmp_path / "jeeves-01"
    d.mkdir()
    (d / "a.mcap").write_bytes(b"x")
    (d / "b.mcap").write_bytes(b"y")
    (d / "c").mkdir()
    (d / "c" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (d / "notes.txt").write_text("not a log")
    (tmp_path / "slow.yaml").write_text("seed: 1\n")
    return d


def test_csv_rows_become_jobs_with_paths_relative_to_the_manifest(logs: Path):
    m = logs.parent / "fleet.csv"
    m.write_text(
        "robot,recorded,log,config,group\n"
        "r1,2024-05-01,jeeves-01/a.mcap,slow.yaml,figure8\n"
        "\n"
        "r1,2024-05-02T10:30:00+02:00,jeeves-01/a.mcap; jeeves-01/b.mcap,,\n"
    )
    jobs = read_manifest(m)
    assert [j.name for j in jobs] == ["r1_20240501_a", "r1_20240502T083000_a"]
    assert jobs[0].config == logs.parent / "slow.yaml" and jobs[0].group == "figure8"
    assert jobs[1].logs == (logs / "a.mcap", logs / "b.mcap") and jobs[1].config is None
    assert jobs[1].recorded == datetime(2024, 5, 2, 8, 30)  # the offset converted to UTC
    assert jobs[1].group is None and jobs[1].source == "fleet.csv row 4"


def test_yaml_jobs_take_a_path_or_a_list(logs: Path):
    m = logs.parent / "fleet.yaml"
    m.write_text(
        "jobs:\n"
        "  - {robot: r2, recorded: 2024-06-01, log: jeeves-01/c, group: manual}\n"
        "  - {robot: r2, recorded: '2024-06-02T00:00:01', log: [jeeves-01/a.mcap, jeeves-01/b.mcap]}\n"
    )
    jobs = read_manifest(m)
    assert [j.robot for j in jobs] == ["r2", "r2"]
    assert jobs[0].logs == (logs / "c",) and jobs[0].recorded == datetime(2024, 6, 1)
    assert len(jobs[1].logs) == 2 and jobs[1].name == "r2_20240602T000001_a"


def test_directory_and_glob_give_one_job_per_log(logs: Path):
    os.utime(logs / "a.mcap", (1_700_000_000, 1_700_000_000))
    jobs = read_manifest(logs)
    assert [j.logs[0].name for j in jobs] == ["a.mcap", "b.mcap", "c"]
    assert {j.robot for j in jobs} == {"jeeves-01"}
    assert jobs[0].recorded == datetime(2023, 11, 14, 22, 13, 20)
    globbed = read_manifest(str(logs / "*.mcap"))
    assert [j.logs[0].name for j in globbed] == ["a.mcap", "b.mcap"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("robot,recorded\nr1,2024-01-01\n", r"row 1: expected the header .*add log"),
        ("robot,recorded,log,colour\nr1,2024-01-01,a.mcap,red\n", r"row 1: .*remove or rename colour"),
        ("robot,recorded,log\nr1,yesterday,jeeves-01/a.mcap\n", r"row 2: recorded: expected an ISO date"),
        ("robot,recorded,log\n,2024-01-01,jeeves-01/a.mcap\n", r"row 2: robot: expected a name"),
        ("robot,recorded,log\nr1,2024-01-01,jeeves-01/zz.mcap\n", r"row 2: log: expected an existing path"),
        ("robot,recorded,log\nr1,2024-01-01,;\n", r"row 2: log: expected one or more log paths"),
        ("robot,recorded,log\nr1,2024-01-01,jeeves-01/a.mcap,extra\n", r"row 2: expected 3 comma-separated"),
        ("robot,recorded,log,config\nr1,2024-01-01,jeeves-01/a.mcap,nope.yaml\n", r"row 2: config: expected"),
        (
            "robot,recorded,log\nr1,2024-01-01,jeeves-01/a.mcap\nr1,2024-01-01,jeeves-01/a.mcap\n",
            r"row 3: expected each robot, recorded, log once, found a repeat of fleet.csv row 2",
        ),
        ("robot,recorded,log\n", r"lists no jobs"),
    ],
)
def test_bad_csv_rows_are_one_line_errors(logs: Path, text: str, match: str):
    m = logs.parent / "fleet.csv"
    m.write_text(text)
    with pytest.raises(BatchError, match=match) as err:
        read_manifest(m)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("- robot: r1\n", r"expected one key 'jobs'"),
        ("jobs:\n  - [r1]\n", r"jobs\[1\]: expected a mapping"),
        (
            "jobs:\n  - {robot: r1, recorded: 2024-01-01, log: jeeves-01/a.mcap, when: x}\n",
            r"unknown key when",
        ),
        ("jobs:\n  - {robot: r1, recorded: 2024-01-01, log: 3}\n", r"jobs\[1\]: log: expected a path"),
        ("jobs: [\n", r"not valid YAML"),
    ],
)
def test_bad_yaml_manifests_are_one_line_errors(logs: Path, text: str, match: str):
    m = logs.parent / "fleet.yaml"
    m.write_text(text)
    with pytest.raises(BatchError, match=match) as err:
        read_manifest(m)
    assert "\n" not in str(err.value)


def test_wrong_kinds_of_argument_are_refused(logs: Path, tmp_path: Path):
    with pytest.raises(BatchError, match="a single rosbag2 log"):
        read_manifest(logs / "c")
    with pytest.raises(BatchError, match=r"expected a \.csv or \.yaml file"):
        read_manifest(logs / "notes.txt")
    with pytest.raises(BatchError, match="not found"):
        read_manifest(tmp_path / "missing.csv")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BatchError, match="holds no logs"):
        read_manifest(tmp_path / "empty")
    with pytest.raises(BatchError, match="holds no logs"):
        read_manifest(str(tmp_path / "*.bag"))
