"""Measurements of one parameter, checked and arranged as a balanced Gauge R&R design.

``build_data`` turns long rows (part, operator, trial, value) into:

* :class:`CrossedData` (every operator measures every part): ``values`` (n_parts, n_operators,
  n_trials) float64;
* :class:`NestedData` (each part is measured by one operator only): ``values`` (n_operators,
  n_parts_per_operator, n_trials) float64.

Labels keep their order of first appearance. Every refusal is a one-line :class:`GrrError` giving
what was expected, what was found and how to fix it.
"""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import GrrError

MAX_LISTED = 5


class Design(str, enum.Enum):
    """Closed set of study designs; AUTO picks nested when every part has a single operator."""

    AUTO = "auto"
    CROSSED = "crossed"
    NESTED = "nested"


class ZeroVariationError(GrrError):
    """All values of a parameter are equal: there is nothing to decompose."""


@dataclass(frozen=True)
class Measurement:
    """One measured value; ``source`` says where it came from (file and line) for messages."""

    part: str
    operator: str
    trial: str
    value: float
    source: str = ""


@dataclass(frozen=True)
class CrossedData:
    """A balanced crossed study: ``values`` (n_parts, n_operators, n_trials) float64, in ``unit``."""

    name: str
    unit: str
    parts: tuple[str, ...]
    operators: tuple[str, ...]
    values: NDArray[np.float64]

    @property
    def n_trials(self) -> int:
        """Trials per part x operator cell."""
        return int(self.values.shape[2])

    @property
    def design(self) -> Design:
        """Always :attr:`Design.CROSSED`."""
        return Design.CROSSED


@dataclass(frozen=True)
class NestedData:
    """A balanced nested study: ``values`` (n_operators, n_parts_per_operator, n_trials) float64.

    ``part_labels[j]`` are the labels of the parts operator ``j`` measured.
    """

    name: str
    unit: str
    operators: tuple[str, ...]
    part_labels: tuple[tuple[str, ...], ...]
    values: NDArray[np.float64]

    @property
    def n_trials(self) -> int:
        """Trials per part."""
        return int(self.values.shape[2])

    @property
    def design(self) -> Design:
        """Always :attr:`Design.NESTED`."""
        return Design.NESTED


GrrData = CrossedData | NestedData


def _listing(items: Sequence[str]) -> str:
    shown = "; ".join(items[:MAX_LISTED])
    more = len(items) - MAX_LISTED
    return shown + (f"; and {more} more" if more > 0 else "")


def _check_values(rows: Sequence[Measurement], name: str) -> None:
    if not rows:
        raise GrrError(f"parameter '{name}' has no measurements; expected part, operator, trial, value rows")
    bad = [r for r in rows if not np.isfinite(r.value)]
    if bad:
        where = _listing([f"{r.source or 'part ' + r.part} ({r.value})" for r in bad])
        raise GrrError(
            f"parameter '{name}': {len(bad)} value(s) are not finite numbers: {where}; "
            "remove or re-measure those trials"
        )
    seen: Counter[tuple[str, str, str]] = Counter((r.part, r.operator, r.trial) for r in rows)
    dup = [f"part {p} × operator {o} trial {t} ({c} times)" for (p, o, t), c in seen.items() if c > 1]
    if dup:
        raise GrrError(
            f"parameter '{name}': each part × operator × trial must appear once, repeated: "
            f"{_listing(dup)}; renumber the trials or drop the duplicates"
        )


def _check_counts(rows: Sequence[Measurement], name: str) -> None:
    operators = list(dict.fromkeys(r.operator for r in rows))
    parts = list(dict.fromkeys(r.part for r in rows))
    if len(operators) < 2:
        raise GrrError(
            f"parameter '{name}': a Gauge R&R needs at least 2 operators, found 1 ({operators[0]}); "
            "add trials by another operator (calibration method or session)"
        )
    if len(parts) < 2:
        raise GrrError(
            f"parameter '{name}': a Gauge R&R needs at least 2 parts, found 1 ({parts[0]}); "
            "add trials on another part (robot or sensor mounting)"
        )


def _resolve_design(rows: Sequence[Measurement], design: Design) -> Design:
    if design is not Design.AUTO:
        return design
    ops_per_part: dict[str, set[str]] = {}
    for r in rows:
        ops_per_part.setdefault(r.part, set()).add(r.operator)
    single = all(len(s) == 1 for s in ops_per_part.values())
    return Design.NESTED if single else Design.CROSSED


def _expected_count(counts: Sequence[int]) -> int:
    tally = Counter(counts)
    return max(tally, key=lambda c: (tally[c], c))


def _check_trials(n_trials: int, name: str) -> None:
    if n_trials < 2:
        raise GrrError(
            f"parameter '{name}': a Gauge R&R needs at least 2 trials per part and operator, found "
            f"{n_trials}; repeat each measurement at least twice"
        )


def _check_variation(values: NDArray[np.float64], name: str) -> None:
    spread = float(np.ptp(values))
    scale = float(np.max(np.abs(values)))
    if spread <= 1e-12 * scale or spread == 0.0:
        raise ZeroVariationError(
            f"parameter '{name}': all {values.size} values are equal ({values.flat[0]:.6g}); a Gauge R&R "
            "needs variation to decompose; check the inputs or leave this parameter out"
        )


def _crossed(rows: Sequence[Measurement], name: str, unit: str) -> CrossedData:
    parts = tuple(dict.fromkeys(r.part for r in rows))
    operators = tuple(dict.fromkeys(r.operator for r in rows))
    cells: dict[tuple[str, str], list[float]] = {(p, o): [] for p in parts for o in operators}
    for r in rows:
        cells[(r.part, r.operator)].append(r.value)
    expected = _expected_count([len(v) for v in cells.values()])
    odd = [
        f"part {p} × operator {o} has {len(v)} trials, expected {expected}"
        for (p, o), v in cells.items()
        if len(v) != expected
    ]
    if odd:
        raise GrrError(
            f"parameter '{name}': unbalanced crossed study: {_listing(odd)}; every part × operator cell "
            "needs the same number of trials (add or drop trials, or pass design 'nested')"
        )
    _check_trials(expected, name)
    values = np.array([[cells[(p, o)] for o in operators] for p in parts], dtype=np.float64)
    _check_variation(values, name)
    return CrossedData(name=name, unit=unit, parts=parts, operators=operators, values=values)


def _nested(rows: Sequence[Measurement], name: str, unit: str) -> NestedData:
    operators = tuple(dict.fromkeys(r.operator for r in rows))
    by_op: dict[str, dict[str, list[float]]] = {o: {} for o in operators}
    for r in rows:
        by_op[r.operator].setdefault(r.part, []).append(r.value)
    n_parts = _expected_count([len(v) for v in by_op.values()])
    odd = [
        f"operator {o} has {len(v)} parts, expected {n_parts}" for o, v in by_op.items() if len(v) != n_parts
    ]
    if n_parts < 2:
        odd.append(f"each operator has {n_parts} part, expected at least 2")
    counts = [len(t) for parts in by_op.values() for t in parts.values()]
    n_trials = _expected_count(counts)
    odd += [
        f"part {p} (operator {o}) has {len(t)} trials, expected {n_trials}"
        for o, parts in by_op.items()
        for p, t in parts.items()
        if len(t) != n_trials
    ]
    if odd:
        raise GrrError(
            f"parameter '{name}': unbalanced nested study: {_listing(odd)}; every operator needs the same "
            "number of parts and every part the same number of trials"
        )
    _check_trials(n_trials, name)
    values = np.array([list(by_op[o].values()) for o in operators], dtype=np.float64)
    _check_variation(values, name)
    labels = tuple(tuple(by_op[o]) for o in operators)
    return NestedData(name=name, unit=unit, operators=operators, part_labels=labels, values=values)


def build_data(
    rows: Sequence[Measurement], name: str = "value", unit: str = "", design: Design = Design.AUTO
) -> GrrData:
    """Check long rows of one parameter and arrange them as a balanced design.

    ``design`` AUTO gives nested when every part label occurs with one operator only, crossed
    otherwise; NESTED treats part labels as local to their operator. Raises :class:`GrrError` for
    non-finite values, duplicates, fewer than 2 operators / parts / trials, unbalanced cells, and
    :class:`ZeroVariationError` when all values are equal.
    """
    _check_values(rows, name)
    _check_counts(rows, name)
    if _resolve_design(rows, design) is Design.NESTED:
        return _nested(rows, name, unit)
    return _crossed(rows, name, unit)
