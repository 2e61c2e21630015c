"""Renders a :class:`~calibtool.result.CalibrationResult` into a run directory.

JSON, YAML, URDF/xacro, ROS 2 launch, TUM trajectories, the effective config and an HTML report
with plots. ``write_run_dir`` is the entry point; the modules render one kind of file each.
"""

from calibtool.report.run_dir import write_run_dir

__all__ = ["write_run_dir"]
