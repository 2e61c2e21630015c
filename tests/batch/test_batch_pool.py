"""Batches of small simulated logs on the process pool: results, failure isolation, resume, --force,
atomic run directories, and a worker that dies."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calibtool.batch import job as job_mod
from calibtool.batch.backends import ProcessPool, WorkerLost
from calibtool.batch.job import JOB_FILE, JobTask, run_job
from calibtool.batch.run import RUNS, remove_leftovers
from calibtool.cli import app
from calibtool.errors import EXIT_FAILED

runner = CliRunner()


def _manifest(base: Path, logs: dict[str, Path], rows: list[tuple[str, str, str]]) -> Path:
    m = base / "fleet.csv"
    m.write_text("robot,recorded,log,group\n" + "".join(f"{r},{d},{logs[k]},g\n" for r, d, k in rows))
    return m


def _batch(*args: str) -> tuple[int, str, dict]:
    res = runner.invoke(app, ["batch", *args, "--no-em", "--no-html", "--jobs", "2", "-q"])
    out = Path(args[args.index("--out") + 1])
    data = json.loads((out / "batch.json").read_text()) if (out / "batch.json").is_file() else {}
    return res.exit_code, res.output, data


@pytest.fixture(scope="module")
def first_run(small_logs, tmp_path_factory):
    base = tmp_path_factory.mktemp("pool")
    m = _manifest(
        base,
        small_logs,
        [("r1", "2024-01-01", "log0"), ("r1", "2024-02-01", "bad"), ("r2", "2024-01-02", "log1")],
    )
    out = base / "out"
    code, output, data = _batch(str(m), "--out", str(out))
    return m, out, code, output, data


def test_every_good_log_is_solved_and_the_corrupt_one_is_one_failed_entry(first_run):
    _, out, code, output, data = first_run
    assert code == EXIT_FAILED, output
    by_name = {j["name"]: j for j in data["jobs"]}
    assert [j["name"] for j in data["jobs"]] == ["r1_20240101_log0", "r1_20240201_bad", "r2_20240102_log1"]
    bad = by_name["r1_20240201_bad"]
    assert bad["status"] == "error" and bad["exit_code"] == 3 and bad["result"] is None
    assert "bad.mcap" in bad["reason"] and "\n" not in bad["reason"]
    for name in ("r1_20240101_log0", "r2_20240102_log1"):
        j = by_name[name]
        assert j["status"] in ("ok", "degenerate") and j["exit_code"] in (0, 6)
        assert Path(j["result"]).is_file() and (Path(j["result"]).parent / JOB_FILE).is_file()
        assert j["inputs"] and all(len(h) == 64 for h in j["input_sha256"].values())
    assert sorted(p.name for p in (out / RUNS).iterdir()) == ["r1_20240101_log0", "r2_20240102_log1"]
    fleet = json.loads((out / "fleet.json").read_text())
    assert fleet["robots"]["r1"]["flags"][0]["flag"] == "failed"
    cfg = json.loads(Path(by_name["r1_20240101_log0"]["result"]).read_text())["effective_config"]
    assert cfg["frontend"]["kiss"]["lidar"]["max_num_threads"] == max(1, (os.cpu_count() or 1) // 2)
    assert "1 failed" in output


def test_a_rerun_skips_finished_jobs_and_force_redoes_them(first_run, small_logs):
    m, out, _, _, _ = first_run
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / RUNS).iterdir()}
    code, _, again = _batch(str(m), "--out", str(out))
    assert code == EXIT_FAILED
    skipped = {j["name"]: j["skipped"] for j in again["jobs"]}
    assert skipped == {"r1_20240101_log0": True, "r1_20240201_bad": False, "r2_20240102_log1": True}
    assert {p.name: p.stat().st_mtime_ns for p in (out / RUNS).iterdir()} == mtimes
    # one job again with --force: only its run directory is replaced
    one = _manifest(out.parent, small_logs, [("r2", "2024-01-02", "log1")])
    code, _, forced = _batch(str(one), "--out", str(out), "--force")
    assert code == 0 and forced["jobs"][0]["skipped"] is False
    assert (out / RUNS / "r2_20240102_log1").stat().st_mtime_ns != mtimes["r2_20240102_log1"]
    assert (out / RUNS / "r1_20240101_log0").stat().st_mtime_ns == mtimes["r1_20240101_log0"]


def test_a_log_with_a_new_mtime_gets_a_new_input_key(first_run, small_logs):
    before = first_run[4]
    key = {j["name"]: j["key"] for j in before["jobs"]}["r1_20240101_log0"]
    log = small_logs["log0"]
    mcap = next(log.glob("*.mcap"))
    st = mcap.stat()
    os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    try:
        new_key, _ = job_mod.input_key((log,), None, em=False)
    finally:
        os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert new_key != key and job_mod.input_key((log,), None, em=False)[0] == key


def test_a_job_interrupted_while_writing_leaves_no_run_directory(small_logs, tmp_path, monkeypatch):
    from calibtool.report import run_dir

    def half_then_interrupt(result, into, **kw):  # type: ignore[no-untyped-def]
        (into / "result.json").write_text("{")
        raise KeyboardInterrupt

    monkeypatch.setattr(run_dir, "render_into", half_then_interrupt)
    target = tmp_path / RUNS / "job"
    task = JobTask("job", (str(small_logs["log0"]),), None, str(target), "k", em=False)
    with pytest.raises(KeyboardInterrupt):
        run_job(task)
    assert list((tmp_path / RUNS).iterdir()) == []  # neither the run directory nor its temporary


def test_leftovers_of_a_killed_job_are_removed_but_run_directories_kept(tmp_path):
    runs = tmp_path / RUNS
    (runs / ".a.tmp-1234abcd").mkdir(parents=True)
    (runs / ".a.old-1234abcd").mkdir()
    (runs / "a").mkdir()
    assert sorted(p.name for p in remove_leftovers(runs)) == [".a.old-1234abcd", ".a.tmp-1234abcd"]
    assert [p.name for p in runs.iterdir()] == ["a"]


def die_first_time(marker: str) -> int:
    """Kill the own worker process on the first call (``marker`` missing); then return the pid."""
    m = Path(marker)
    if not m.exists():
        m.write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return os.getpid()


def test_a_killed_pool_worker_is_replaced_and_its_task_run_again(tmp_path):
    with ProcessPool(1, retries=1) as pool:
        results = dict(pool.map_unordered(die_first_time, [str(tmp_path / "m")]))
    assert isinstance(results[0], int) and (tmp_path / "m").is_file()
    with ProcessPool(1, retries=0) as pool:
        lost = dict(pool.map_unordered(die_first_time, [str(tmp_path / "m2")]))
    assert isinstance(lost[0], WorkerLost) and "died" in lost[0].reason


def test_kiss_icp_threads_are_the_cores_per_worker_unless_the_config_sets_them():
    from calibtool.config import config_from_dict

    cfg = job_mod.with_threads(config_from_dict({}, "defaults"), 3)
    assert cfg.frontend.kiss.lidar.max_num_threads == 3 and cfg.frontend.kiss.rgbd.max_num_threads == 3
    given = config_from_dict({"frontend": {"kiss": {"lidar": {"max_num_threads": 2}}}}, "given")
    kept = job_mod.with_threads(given, 1)
    assert kept.frontend.kiss.lidar.max_num_threads == 2 and kept.frontend.kiss.rgbd.max_num_threads == 1


def test_jobs_share_a_front_end_cache(small_logs, tmp_path):
    """Two rounds of a batch over the same logs: the second measures nothing again (--cache)."""
    m = _manifest(tmp_path, small_logs, [("r1", "2024-01-01", "log0"), ("r2", "2024-01-02", "log1")])
    cache = tmp_path / "cache"
    notes = []
    for k in range(2):
        out = tmp_path / f"round{k}"
        code, output, data = _batch(str(m), "--out", str(out), "--cache", str(cache))
        assert code == 0, output
        for j in data["jobs"]:
            notes.append(json.loads(Path(j["result"]).read_text())["notes"][-1])
    assert all(n.startswith("front end: 0 of 3 ") for n in notes[:2]), notes
    assert all(n.startswith("front end: 3 of 3 ") for n in notes[2:]), notes
