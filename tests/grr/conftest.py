"""Shared fixtures of the Gauge R&R tests: the published reference studies and small fake studies."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from grr_fakes import rows_of

from calibtool.grr.data import CrossedData, build_data

DATA_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "grr"


def _reference(stem: str) -> tuple[Path, dict[str, Any]]:
    csv_path, json_path = DATA_DIR / f"{stem}.csv", DATA_DIR / f"{stem}_expected.json"
    if not (csv_path.is_file() and json_path.is_file()):
        pytest.skip(f"published Gauge R&R study {stem} not found under {DATA_DIR.resolve()}")
    return csv_path, json.loads(json_path.read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def aiag() -> tuple[Path, dict[str, Any]]:
    """(CSV path, expected JSON) of the AIAG MSA 4th ed. / Minitab crossed example."""
    return _reference("grr_aiag_msa4")


@pytest.fixture(scope="session")
def sixsigma() -> tuple[Path, dict[str, Any]]:
    """(CSV path, expected JSON) of the R SixSigma ss.data.rr example."""
    return _reference("grr_sixsigma_ssdatarr")


@pytest.fixture(scope="session")
def aiag_data(aiag: tuple[Path, dict[str, Any]]) -> CrossedData:
    """The AIAG study as crossed data."""
    data = build_data(rows_of(aiag[0]))
    assert isinstance(data, CrossedData)
    return data


@pytest.fixture(scope="session")
def sixsigma_data(sixsigma: tuple[Path, dict[str, Any]]) -> CrossedData:
    """The SixSigma study as crossed data."""
    data = build_data(rows_of(sixsigma[0]))
    assert isinstance(data, CrossedData)
    return data
