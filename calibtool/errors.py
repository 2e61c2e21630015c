"""The one exception tree of calibtool.

Library code raises these; only ``cli.py`` turns them into a message and an exit code.
Every message states what was expected, what was found and how to fix it, on one line.
"""

from __future__ import annotations


class CalibtoolError(Exception):
    """Root of every error calibtool raises on purpose."""

    exit_code = 1


class ConfigError(CalibtoolError):
    """A configuration file or option is invalid."""

    exit_code = 2


class LogError(CalibtoolError):
    """A recorded log cannot be read, or lacks what is asked of it."""

    exit_code = 3


class TransformError(CalibtoolError):
    """A transform cannot be looked up (unknown frame, out of time range)."""

    exit_code = 3


class SimulationError(CalibtoolError):
    """A simulation scenario is invalid."""

    exit_code = 2


class FrontendError(CalibtoolError):
    """Odometry, plane extraction or association failed on the given data."""

    exit_code = 4


class SolverError(CalibtoolError):
    """The factor graph could not be built or solved."""

    exit_code = 4


class OutputError(CalibtoolError):
    """An output directory or file cannot be written (exists, not writable)."""

    exit_code = 5


class GrrError(CalibtoolError):
    """A Gauge R&R study's input is invalid (missing cells, bad numbers)."""

    exit_code = 2


class BatchError(CalibtoolError):
    """A batch manifest is invalid, or the batch cannot run (no Dask, a scheduler not answering)."""

    exit_code = 2


class PlanningError(CalibtoolError):
    """``plan-next`` cannot plan: no belief in the run directory, a failed solve, no free space
    around the start, a footprint wider than every passage, impossible limits."""

    exit_code = 8


# Exit codes of ``calibtool solve`` when it ran to the end but the result is not a full calibration
# (errors above use 1-5; 70 is an internal error, 130 an interrupt). ``ok`` exits 0.
EXIT_DEGENERATE = 6
"""Some parameter is not determined by the data: the deployable files hold it at its initial guess."""
EXIT_FAILED = 7
"""The solve failed: no deployable files were written; result.json and report.html say why."""
EXIT_NO_GAIN = 9
"""``plan-next`` found no reachable drive that reduces the uncertainty (PLAN.yaml says why)."""


def one_line(text: str) -> str:
    """Collapse whitespace so an error message stays on one line."""
    return " ".join(str(text).split())
