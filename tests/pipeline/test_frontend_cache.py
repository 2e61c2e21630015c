"""The front-end cache: a log measured once is not measured again, and the result does not change."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny_logs import tiny_logs
from typer.testing import CliRunner

from calibtool.cli import app
from calibtool.config import config_from_dict
from calibtool.io import open_log
from calibtool.pipeline.cache import SUFFIX, FrontendCache, log_digest
from calibtool.pipeline.discover import discover
from calibtool.pipeline.solve import solve_logs
from calibtool.result.provenance import build_provenance


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return tiny_logs(tmp_path_factory.mktemp("cache_logs"), range(2))


def _estimates(result) -> tuple[np.ndarray, list[str]]:
    """Every estimate and covariance entry, and every verdict with the status."""
    values, words = [], [result.status.value]
    for name, s in sorted(result.sensors.items()):
        values += [s.T_base_sensor.ravel(), s.covariance.ravel(), [s.time_offset_s]]
        words += [f"{name}.{k}:{v.value}" for k, v in sorted(s.observable.items())]
    values += [list(result.odometry.params.values()), result.odometry.covariance.ravel()]
    return np.concatenate([np.asarray(v, float) for v in values]), words


def _same(a, b) -> bool:
    """The same solve: GTSAM's and KISS-ICP's threads leave the last bits of a solve to chance
    (two plain solves of a log differ by 1e-15), nothing more."""
    (va, wa), (vb, wb) = _estimates(a), _estimates(b)
    return wa == wb and va.shape == vb.shape and np.allclose(va, vb, rtol=1e-9, atol=1e-12)


def _entries(root: Path) -> list[Path]:
    return sorted(root.rglob(f"*{SUFFIX}"))


def test_a_log_measured_before_is_taken_from_the_cache_with_the_same_result(logs, tmp_path):
    cfg = config_from_dict({})
    cache = tmp_path / "cache"
    first = solve_logs(logs[:1], cfg, cache_dir=cache)
    assert first.notes[-1].startswith("front end: 0 of 3 sensor measurements reused")
    stored = _entries(cache)
    assert len(stored) >= 3  # a sensor measured again from the solution is stored too

    both = solve_logs(logs, cfg, cache_dir=cache)
    assert both.notes[-1].startswith("front end: 3 of ")
    plain = solve_logs(logs, cfg)
    assert _same(both, plain)
    assert both.notes[:-1] == plain.notes


def test_a_copy_of_a_log_hits_and_another_setting_misses(logs, tmp_path, monkeypatch):
    cfg = config_from_dict({})
    sha = {r["path"]: r["sha256"] for r in build_provenance(logs, 0, "test")["inputs"]}
    with open_log([logs[0]]) as log:
        setup = discover(log, cfg, None, include_laser2d=True)
    key = FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, cfg, None, 0.0, None)

    copy = tmp_path / "elsewhere"
    shutil.copytree(logs[0], copy)
    sha_copy = {r["path"]: r["sha256"] for r in build_provenance([copy], 0, "test")["inputs"]}
    assert FrontendCache.key(log_digest(copy, sha_copy), 0, "re05", setup, cfg, None, 0.0, None) == key

    finer = config_from_dict({"frontend": {"keyframes": {"min_translation_m": 0.05}}})
    other_plan = config_from_dict({"planning": {"footprint_radius_m": 0.5}})
    guess = np.eye(4)
    variants = {
        "setting": FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, finer, None, 0.0, None),
        "position": FrontendCache.key(log_digest(logs[0], sha), 1, "re05", setup, cfg, None, 0.0, None),
        "guess": FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, cfg, guess, 0.0, None),
        "shift": FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, cfg, None, 0.01, None),
        "deskew": FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, cfg, None, 0.0, guess),
        "sensor": FrontendCache.key(log_digest(logs[0], sha), 0, "kinect", setup, cfg, None, 0.0, None),
    }
    assert all(v != key for v in variants.values()), [k for k, v in variants.items() if v == key]
    assert len(set(variants.values())) == len(variants)
    # the planning section does not touch the front end
    assert FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, other_plan, None, 0.0, None) == key
    # other code (an edited source file, another kiss-icp) does not read this code's entries
    monkeypatch.setattr("calibtool.pipeline.cache.code_digest", lambda: "other code")
    assert FrontendCache.key(log_digest(logs[0], sha), 0, "re05", setup, cfg, None, 0.0, None) != key


def test_the_key_does_not_depend_on_the_process_hash_seed(logs):
    script = (
        "import sys\n"
        "from calibtool.config import config_from_dict\n"
        "from calibtool.io import open_log\n"
        "from calibtool.pipeline.cache import FrontendCache\n"
        "from calibtool.pipeline.discover import discover\n"
        "cfg = config_from_dict({})\n"
        "with open_log([sys.argv[1]]) as log:\n"
        "    setup = discover(log, cfg, None, include_laser2d=True)\n"
        "print(FrontendCache.key([['a', 'b']], 0, 're05', setup, cfg, None, 0.0, None))\n"
    )
    keys = set()
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        done = subprocess.run(
            [sys.executable, "-c", script, str(logs[0])], env=env, capture_output=True, text=True, check=True
        )
        keys.add(done.stdout.strip())
    assert len(keys) == 1, keys


def test_an_unreadable_entry_is_measured_again_and_replaced(logs, tmp_path):
    cfg = config_from_dict({})
    cache = tmp_path / "cache"
    reference = solve_logs(logs[:1], cfg, cache_dir=cache)
    for p in _entries(cache):
        p.write_bytes(p.read_bytes()[:100])  # cut short
    again = solve_logs(logs[:1], cfg, cache_dir=cache)
    assert again.notes[-1].startswith("front end: 0 of ")
    assert _same(again, reference)
    third = solve_logs(logs[:1], cfg, cache_dir=cache)  # the entries were written anew
    assert third.notes[-1].startswith("front end: 3 of ")
    assert not list(cache.rglob("*.tmp"))


def test_a_cache_path_that_is_a_file_is_refused_in_one_line(logs, tmp_path):
    f = tmp_path / "cache"
    f.write_text("x")
    res = CliRunner().invoke(app, ["solve", str(logs[0]), "--out", str(tmp_path / "run"), "--cache", str(f)])
    assert res.exit_code == 5, res.output
    assert "front-end cache" in res.output and "is a file" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "run").exists()
