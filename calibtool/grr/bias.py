"""Bias of each operator (calibration method) against known truth, for simulated studies.

Bias of a trial = measured value - true value of its part, in the parameter's unit (angles are
unwrapped next to the truth by the study loader). Per operator: mean, sample sd (ddof 1; None for a
single trial) and n, over the parts that have a truth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from calibtool.grr.data import CrossedData, GrrData


@dataclass(frozen=True)
class BiasStats:
    """Bias of one operator over the trials on parts with known truth."""

    operator: str
    mean: float
    sd: float | None
    n: int

    def to_dict(self) -> dict[str, float | int | None]:
        """Plain data for grr.json."""
        return {"mean": self.mean, "sd": self.sd, "n": self.n}


def _trials_by_operator(data: GrrData) -> dict[str, list[tuple[str, np.ndarray]]]:
    out: dict[str, list[tuple[str, np.ndarray]]] = {}
    for j, op in enumerate(data.operators):
        if isinstance(data, CrossedData):
            out[op] = [(p, data.values[i, j]) for i, p in enumerate(data.parts)]
        else:
            out[op] = [(p, data.values[j, i]) for i, p in enumerate(data.part_labels[j])]
    return out


def bias_by_operator(data: GrrData, truth_by_part: Mapping[str, float]) -> tuple[BiasStats, ...]:
    """Bias statistics per operator; empty when no part of ``data`` has a truth."""
    stats = []
    for op, trials in _trials_by_operator(data).items():
        errors = [v - truth_by_part[p] for p, vals in trials if p in truth_by_part for v in vals.tolist()]
        if not errors:
            continue
        arr = np.asarray(errors, dtype=np.float64)
        sd = float(arr.std(ddof=1)) if arr.size > 1 else None
        stats.append(BiasStats(operator=op, mean=float(arr.mean()), sd=sd, n=int(arr.size)))
    return tuple(stats)
