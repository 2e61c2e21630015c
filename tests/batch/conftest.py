"""Small simulated logs for the batch tests: 6 s of the quick figure-eight, tiny sensors (~0.7 s each)."""

from __future__ import annotations

from pathlib import Path

import pytest
from tiny_logs import tiny_logs


@pytest.fixture(scope="session")
def small_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two good logs (seeds 0, 1) and a corrupt MCAP, in one directory."""
    d = tmp_path_factory.mktemp("batch_logs")
    logs = {p.name: p for p in tiny_logs(d, range(2))}
    bad = d / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a record" * 40)
    logs["bad"] = bad
    return logs
