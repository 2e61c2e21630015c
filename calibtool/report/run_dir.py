"""Write a run directory atomically: everything goes into a temporary sibling, which is then renamed.

A killed or failed run leaves no half-written result and never touches an existing directory;
with ``force`` an existing run directory is replaced only once the new one is complete. The
deployable files (calibration.yaml, URDF, launch) follow :func:`calibtool.report.deploy.plan_deployment`:
held parameters at their initial guess for a degenerate solve, none at all for a failed one.
"""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path
from typing import Any

from calibtool.errors import OutputError, one_line
from calibtool.files import swap_in_dir
from calibtool.planning.belief import BELIEF_FILE
from calibtool.report.deploy import Deployment, calibration_yaml_text, plan_deployment
from calibtool.report.html import report_html
from calibtool.report.plots import FIGURES, render_figures
from calibtool.report.ros_files import launch_py_text, urdf_xacro_text
from calibtool.report.tum import tum_filename, tum_text
from calibtool.result import (
    CalibrationResult,
    dumps_json,
    dumps_yaml,
    result_to_json_dict,
)

RUN_MARKER = "result.json"


def check_target(out_dir: Path, force: bool) -> None:
    """Refuse an existing ``out_dir`` without ``force``, and anything but a run directory with it."""
    if not out_dir.exists() and not out_dir.is_symlink():
        return
    if not force:
        raise OutputError(
            f"output directory {out_dir} already exists; choose a new --out or pass --force to replace it"
        )
    if not out_dir.is_dir():
        raise OutputError(
            f"{out_dir} exists and is not a directory; not replacing it even with --force; "
            "choose another --out"
        )
    if any(out_dir.iterdir()) and not (out_dir / RUN_MARKER).is_file():
        raise OutputError(
            f"{out_dir} is not a calibtool run directory (no {RUN_MARKER}); not replacing it even with "
            "--force; choose another --out"
        )


def _write(path: Path, content: str) -> None:
    path.write_text(content, encoding="utf-8")


def run_json_dict(result: CalibrationResult, dep: Deployment | None = None) -> dict[str, Any]:
    """``result.json``: the result's own layout plus ``deployment`` (what the deployable files hold)."""
    return {**result_to_json_dict(result), "deployment": (dep or plan_deployment(result)).to_json_dict()}


def _deployable_files(dep: Deployment) -> dict[str, str]:
    """calibration.yaml, the URDF snippet and the launch file of ``dep`` (none for a failed solve)."""
    if dep.result is None:
        return {}
    return {
        "calibration.yaml": calibration_yaml_text(dep),
        "sensors.urdf.xacro": urdf_xacro_text(dep.result, dep.held, dep.weak),
        "static_transforms.launch.py": launch_py_text(dep.result, dep.held, dep.weak),
    }


def render_into(result: CalibrationResult, run_dir: Path, *, html: bool = True, jobs: int = 1) -> list[str]:
    """Write every file of a run into the existing empty ``run_dir``; returns the file names.

    jobs: report figures rendered at once (:func:`calibtool.report.plots.render_figures`)."""
    tum = {tum_filename(t): t for t in result.trajectories}
    if len(tum) != len(result.trajectories):
        raise OutputError("two trajectories share a log name and label; give each (name, label) pair once")
    dep = plan_deployment(result)
    files = {
        "result.json": dumps_json(run_json_dict(result, dep)),
        **_deployable_files(dep),
        "config.yaml": "# effective configuration of this run\n" + dumps_yaml(result.effective_config),
        **{name: tum_text(t) for name, t in tum.items()},
    }
    for name, text in files.items():
        _write(run_dir / name, text)
    names = list(files)
    if result.belief_npz is not None:
        (run_dir / BELIEF_FILE).write_bytes(result.belief_npz)
        names.append(BELIEF_FILE)
    if html:
        captions = {key: caption for key, caption, _ in FIGURES}
        _write(
            run_dir / "report.html",
            report_html(result, render_figures(result, jobs=jobs), captions, names, deployment=dep.reason),
        )
        names.append("report.html")
    return names


def write_run_dir(
    result: CalibrationResult,
    out_dir: Path | str,
    *,
    force: bool = False,
    html: bool = True,
    jobs: int = 1,
) -> Path:
    """Write ``result`` as a fresh run directory ``out_dir`` and return its path.

    Files: result.json, calibration.yaml, sensors.urdf.xacro, static_transforms.launch.py (these
    three not for a failed solve), config.yaml, trajectory_<log>_<label>.tum per trajectory and
    (``html``) report.html, its figures rendered ``jobs`` at once.
    Raises :class:`OutputError` when ``out_dir`` exists without ``force`` or cannot be written.
    """
    out_dir = Path(out_dir)
    check_target(out_dir, force)
    tmp = out_dir.with_name(f".{out_dir.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError as err:
        raise OutputError(
            one_line(f"cannot create the run directory beside {out_dir}: {err}; choose a writable --out")
        ) from err
    try:
        render_into(result, tmp, html=html, jobs=jobs)
        check_target(out_dir, force)
        swap_in_dir(tmp, out_dir)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(one_line(f"cannot write the run directory {out_dir}: {err}")) from err
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
