"""Injected faults of a run, decided before any message is written: lost messages and slip bursts.

Each lost-message mask comes from its own random stream (``drop:<topic>``), drawn only when the
stream's ``drop_fraction`` is above 0, so runs without faults consume the same random numbers as
before. :meth:`Faults.record` is what the truth file's ``scenario.faults`` says was injected.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.sim.specs import SlipBurstSpec


@dataclass(frozen=True)
class DroppedStream:
    """One topic's messages: header stamps (N,) ns from the log start, ``lost`` (N,) True = not written."""

    topic: str
    stamps_ns: NDArray[np.int64]
    lost: NDArray[np.bool_]

    @property
    def n_lost(self) -> int:
        """Number of messages not written."""
        return int(np.count_nonzero(self.lost))


def drop_mask(n: int, fraction: float, rng: np.random.Generator | None) -> NDArray[np.bool_]:
    """(n,) True where a message is lost, each with probability ``fraction`` (no draw when 0)."""
    if fraction <= 0 or rng is None:
        return np.zeros(n, dtype=bool)
    return rng.random(n) < fraction


@dataclass(frozen=True)
class Faults:
    """What a run injects beyond the noise: wheel-slip bursts, lost messages per topic, people.

    ``people`` is the plain record of every walking person (with ``time_on_footprint_s``).
    """

    slip_bursts: tuple[SlipBurstSpec, ...] = ()
    dropped: Mapping[str, DroppedStream] = field(default_factory=dict)
    people: tuple[Mapping[str, Any], ...] = ()

    def lost(self, topic: str, n: int) -> NDArray[np.bool_]:
        """(n,) lost mask of a topic's messages (all False for a topic without drops)."""
        d = self.dropped.get(topic)
        return d.lost if d is not None else np.zeros(n, dtype=bool)

    def __bool__(self) -> bool:
        return bool(self.slip_bursts or self.dropped or self.people)

    def record(self, start_time_ns: int) -> dict[str, Any]:
        """Plain data for the truth file: people, slip bursts (s from the log start), lost messages
        per topic (count, total and absolute header stamps of the lost ones)."""
        out: dict[str, Any] = {}
        if self.people:
            out["people"] = [dict(p) for p in self.people]
        if self.slip_bursts:
            out["slip_bursts"] = [b.model_dump(mode="json") for b in self.slip_bursts]
        if self.dropped:
            out["dropped_messages"] = {
                topic: {
                    "count": d.n_lost,
                    "total": len(d.lost),
                    "stamps_ns": [int(start_time_ns + s) for s in d.stamps_ns[d.lost].tolist()],
                }
                for topic, d in self.dropped.items()
            }
        return out
