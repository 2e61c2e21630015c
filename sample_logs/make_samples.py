"""Regenerate the committed sample logs from configs/sim/scenarios/*.yaml.

Usage (from the repository root)::

    .venv/bin/python sample_logs/make_samples.py            # every sample, replacing old ones
    .venv/bin/python sample_logs/make_samples.py jeeves_corridor

Each scenario is written once per entry of its ``formats`` list: ``sample_logs/<name>`` (rosbag2
directory, MCAP + zstd) and ``sample_logs/<name>.bag`` (ROS 1), each with ``.truth.yaml`` and
``.trajectory.tum`` beside it. Fails when a log exceeds 5 MB or all samples exceed 15 MB.
"""

from __future__ import annotations

import sys
from pathlib import Path

from calibtool.pipeline.simulate import default_log_path, log_size_bytes, simulate_scenario
from calibtool.sim.loading import load_scenario
from calibtool.sim.truth import truth_paths

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SAMPLES: tuple[str, ...] = ("jeeves_room_fig8", "jeeves_room_straight", "jeeves_corridor")
MAX_FILE_BYTES = 5_000_000
MAX_TOTAL_BYTES = 15_000_000


def _files(log: Path) -> list[Path]:
    return [*(sorted(log.iterdir()) if log.is_dir() else [log]), *truth_paths(log)]


def main(names: list[str]) -> int:
    """Write the samples named (all by default); print their sizes; non-zero exit when too large."""
    total = 0
    failed = False
    for name in names or list(SAMPLES):
        spec, _ = load_scenario(ROOT / "configs" / "sim" / "scenarios" / f"{name}.yaml")
        for fmt in spec.formats:
            out = default_log_path(HERE / spec.name, fmt)
            summary = simulate_scenario(
                ROOT / "configs" / "sim" / "scenarios" / f"{name}.yaml", out, fmt=fmt, force=True
            )
            size = log_size_bytes(out)
            print(
                f"{out.relative_to(ROOT)}: {summary.duration_s:.1f} s, {size / 1e6:.2f} MB,"
                f" {summary.wall_time_s:.1f} s to make"
            )
            for f in _files(out):
                total += f.stat().st_size
                if f.stat().st_size > MAX_FILE_BYTES:
                    print(f"  too large: {f.relative_to(ROOT)} {f.stat().st_size / 1e6:.2f} MB > 5 MB")
                    failed = True
    if not names:
        total = sum(f.stat().st_size for f in HERE.rglob("*") if f.is_file())
        print(f"sample_logs total: {total / 1e6:.2f} MB")
        if total > MAX_TOTAL_BYTES:
            print("  too large: sample_logs exceeds 15 MB")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
