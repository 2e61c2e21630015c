"""The Dask backends: a LocalCluster batch, a killed worker's task retried elsewhere, a scheduler that
does not answer, and a clear line when Dask is not installed."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calibtool.batch.backends import DaskBackend
from calibtool.cli import app
from calibtool.errors import BatchError

pytest.importorskip("distributed")
runner = CliRunner()


def _manifest(base: Path, logs: dict[str, Path]) -> Path:
    m = base / "fleet.csv"
    m.write_text(f"robot,recorded,log\nr1,2024-01-01,{logs['log0']}\nr1,2024-02-01,{logs['bad']}\n")
    return m


def test_a_batch_on_a_running_scheduler_solves_and_isolates_the_corrupt_log(small_logs, tmp_path):
    import distributed

    out = tmp_path / "out"
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        res = runner.invoke(
            app,
            [
                "batch",
                str(_manifest(tmp_path, small_logs)),
                "--out",
                str(out),
                "--scheduler",
                cluster.scheduler_address,
                "--no-em",
                "--no-html",
                "-q",
            ],
        )
    assert res.exit_code == 7, res.output
    batch = json.loads((out / "batch.json").read_text())
    status = {e["name"]: e["status"] for e in batch["jobs"]}
    assert status["r1_20240201_bad"] == "error"
    assert status["r1_20240101_log0"] in ("ok", "degenerate")
    assert batch["backend"] == f"Dask scheduler {cluster.scheduler_address}" and batch["workers"] == 1


def test_a_task_whose_worker_is_killed_is_retried_on_another_worker(tmp_path):
    def die_first_time(marker: str) -> int:  # defined here: Dask ships it to the workers by value
        import os
        import signal
        from pathlib import Path

        m = Path(marker)
        if not m.exists():
            m.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return os.getpid()

    marker = tmp_path / "died"
    with DaskBackend(2, retries=1) as backend:
        results = dict(backend.map_unordered(die_first_time, [str(marker)]))
    assert isinstance(results[0], int)
    assert results[0] != int(marker.read_text())  # another worker process ran it


def test_a_scheduler_that_does_not_answer_is_one_line_within_the_timeout(small_logs, tmp_path):
    silent = socket.socket()  # accepts connections (backlog) but never speaks
    silent.bind(("127.0.0.1", 0))
    silent.listen(1)
    port = silent.getsockname()[1]
    try:
        t0 = time.perf_counter()
        res = runner.invoke(
            app,
            [
                "batch",
                str(_manifest(tmp_path, small_logs)),
                "--out",
                str(tmp_path / "out"),
                "--scheduler",
                f"tcp://127.0.0.1:{port}",
                "--timeout-s",
                "2",
            ],
        )
        elapsed = time.perf_counter() - t0
    finally:
        silent.close()
    assert res.exit_code == 2, res.output
    assert "did not answer within 2 s" in res.output and res.output.count("\n") == 1
    assert elapsed < 10


def test_dask_options_without_dask_say_how_to_install_it(small_logs, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ModuleNotFoundError
    res = runner.invoke(
        app, ["batch", str(_manifest(tmp_path, small_logs)), "--out", str(tmp_path / "o"), "--dask"]
    )
    assert res.exit_code == 2 and "pip install calibtool[fleet]" in res.output
    assert res.output.count("\n") == 1 and not (tmp_path / "o").exists()


def test_dask_and_scheduler_together_are_refused(small_logs, tmp_path):
    args = ["batch", str(_manifest(tmp_path, small_logs)), "--out", str(tmp_path / "o"), "--dask"]
    res = runner.invoke(app, [*args, "--scheduler", "tcp://127.0.0.1:1"])
    assert res.exit_code == 2 and "not both" in res.output


def test_workers_with_another_calibtool_version_are_refused_before_any_job(monkeypatch):
    from calibtool.batch import backends

    monkeypatch.setattr(backends, "_import_all", lambda modules: "9.9.9")
    with pytest.raises(BatchError, match=r"runs calibtool 9\.9\.9, this machine .*install calibtool") as err:
        with DaskBackend(1, processes=False):
            pass
    assert "\n" not in str(err.value)
