"""Test-wide setup: the synthetic-log factory of tests/io (``io_bagfactory``) importable from every
test directory (the test directories are not packages), and ``verdicts`` (the status rule)."""

import sys
from pathlib import Path

_IO = str(Path(__file__).resolve().parent / "io")
_TESTS = str(Path(__file__).resolve().parent)  # tests/verdicts.py
for _p in (_IO, _TESTS):
    if _p not in sys.path:
        sys.path.insert(0, _p)
