"""The result package sits below report/: no module of it imports calibtool.report, even lazily."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import calibtool.result

PACKAGE_DIR = Path(calibtool.result.__file__).parent


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_no_result_module_imports_report_or_the_pipeline() -> None:
    modules = sorted(PACKAGE_DIR.glob("*.py"))
    assert len(modules) >= 7, modules
    for path in modules:
        upward = {
            m for m in _imported_modules(path) if m.startswith(("calibtool.report", "calibtool.pipeline"))
        }
        assert not upward, f"{path.name} imports {upward}"


def test_importing_result_loads_no_renderer() -> None:
    code = "import sys, calibtool.result; print(sorted(m for m in sys.modules if 'calibtool.report' in m))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_record_has_no_writer_or_renderer() -> None:
    for name in ("write", "pretty_str", "to_json_dict", "from_json_dict"):
        assert not hasattr(calibtool.result.CalibrationResult, name), name
    assert not hasattr(calibtool.result.Calibration, "to_yaml_dict")
