"""Shared pieces of the solve benchmarks: machine notes, tables, result files, truth comparison.

Not a benchmark itself; ``bench_accuracy.py`` and ``bench_solve.py`` import it (run them from the
project root, as ``make bench-solve`` does).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import os
import platform
import time
from collections.abc import Iterator, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = Path(__file__).resolve().parent / "results"
SAMPLE_LOGS = ROOT / "sample_logs"
QUICK_FIG8 = ROOT / "bench" / "grr_demo" / "fig8_quick.yaml"
"""The quick figure-eight motion of the small logs that batches and tests solve many times."""
TINY_SENSORS = {
    "re05": {"rate_hz": 4.0, "azimuth_steps": 120, "quantum_m": 2.0**-9},
    "kinect": {"rate_hz": 4.0, "resolution": [24, 18]},
    "xtion": {"rate_hz": 4.0, "resolution": [20, 15]},
}
"""Tiny sensors for those logs (robot_overrides' ``sensors``): a 6 s log solves in about 0.7 s."""


def machine() -> dict[str, Any]:
    """Where and when the figures were taken, with the load at that moment."""
    deps = {}
    for pkg in ("calibtool", "gtsam", "kiss-icp", "opencv-python-headless", "opencv-python", "numpy"):
        try:
            deps[pkg] = version(pkg)
        except PackageNotFoundError:
            continue
    return {
        "date_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "loadavg_1_5_15": [round(x, 2) for x in os.getloadavg()],
        "versions": deps,
    }


def write_results(name: str, data: dict[str, Any]) -> Path:
    """``bench/results/<name>.json`` (strict JSON: non-finite numbers become null)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_plain(data), indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def finish(name: str, out: dict[str, Any], t_start: float) -> int:
    """Record the wall time and the load after a benchmark, write its result file, say so; exit 0."""
    out["wall_s"] = time.perf_counter() - t_start
    out["machine_after"] = machine()
    path = write_results(name, out)
    print(f"\ntotal {out['wall_s']:.0f} s; load {out['machine_after']['loadavg_1_5_15']}; wrote {path}")
    return 0


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]], title: str | None = None) -> str:
    """A plain-text table: first column left-aligned, the others right-aligned."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = [] if title is None else [title]
    for k, r in enumerate(cells):
        pairs = enumerate(zip(r, widths, strict=True))
        padded = (c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in pairs)
        lines.append("  ".join(padded))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.3f}"
    return str(v)


def status_of(result: Any) -> str:
    """A result's status as plain text (``ok``, ``degenerate``, ``failed``)."""
    s = result.status
    return str(getattr(s, "value", s))


@contextlib.contextmanager
def reuse_front_end() -> Iterator[dict[str, int]]:
    """Within the block, ``solve_logs`` runs the front end once per (logs, config) and reuses it.

    The front end (KISS-ICP, keyframes, planes, initialization) depends only on the logs and the
    config, not on ``em``; solving the same log with and without EM therefore shares it, and the
    baselines read the same KISS-ICP trajectories. Everything after the front end is the real
    ``solve_logs`` code path. Yields counters ``{"computed": n, "reused": n}``.
    """
    import calibtool.pipeline.solve as solve_mod

    original = solve_mod.measure_logs
    cache: dict[tuple[Any, ...], Any] = {}
    counts = {"computed": 0, "reused": 0}

    def cached(paths, cfg, progress=solve_mod._noop, guesses=None, time_shifts_s=None, jobs=1):  # type: ignore[no-untyped-def]
        seeds = tuple(sorted((k, np.asarray(v).tobytes()) for k, v in (guesses or {}).items()))
        shifts = tuple(sorted((time_shifts_s or {}).items()))
        key = (tuple(str(Path(p).resolve()) for p in paths), cfg.model_dump_json(), seeds, shifts)
        if key in cache:
            counts["reused"] += 1
        else:
            counts["computed"] += 1
            cache[key] = original(paths, cfg, progress, guesses, time_shifts_s, jobs)
        return cache[key]

    solve_mod.measure_logs = cached
    try:
        yield counts
    finally:
        solve_mod.measure_logs = original


def compare_with_truth(result: Any, truth_path: Path, work_dir: Path, tag: str) -> Any:
    """``calibtool compare`` of a :class:`CalibrationResult` (written as result.json) with a truth file."""
    from calibtool.pipeline.compare import compare
    from calibtool.result import dumps_json, result_to_json_dict

    path = work_dir / f"{tag}.result.json"
    path.write_text(dumps_json(result_to_json_dict(result)), encoding="utf-8")
    return compare(path, truth_path)


def pose_errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error mm, rotation error deg) of an estimate; NaN for a failed (NaN) estimate."""
    from calibtool.geometry import pose_error

    if not np.all(np.isfinite(T_est)):
        return float("nan"), float("nan")
    dt_m, dr_rad = pose_error(T_est, T_true)
    return 1e3 * dt_m, math.degrees(dr_rad)


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MB.

    ``VmHWM`` of /proc/self/status (the high-water mark of this process image). Not
    ``ru_maxrss``: on Linux a child started with fork + exec inherits the parent's RSS at the fork
    in its ``ru_maxrss``, so a child of a big parent reports the parent's size. Falls back to
    ``ru_maxrss`` (KiB) where /proc is missing.
    """
    hwm = _proc_status_mb("VmHWM")
    if math.isfinite(hwm):
        return hwm
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def current_rss_mb() -> float:
    """Current resident set size, MB (``VmRSS`` of /proc/self/status; NaN where unavailable)."""
    return _proc_status_mb("VmRSS")


def _proc_status_mb(field: str) -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")
