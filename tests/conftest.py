"""Test-wide setup: the synthetic-log factory of tests/io (``io_bagfactory``) importable from every
test directory (the test directories are not packages)."""

import sys
from pathlib import Path

_IO = str(Path(__file__).resolve().parent / "io")
if _IO not in sys.path:
    sys.path.insert(0, _IO)
