"""A TF tree read from a log: static and dynamic edges, chained lookups with interpolation.

Conventions (REP-103): an edge ``parent -> child`` holds ``T_parent_child`` (maps child coordinates
into the parent frame). ``lookup(target, source, stamp_ns)`` returns ``T_target_source``, walking
the tree in either direction. Static edges hold at any time (the latest published value is used).
Dynamic edges are interpolated (linear translation, slerp rotation) and answer only inside their
recorded span, widened by ``tolerance_ns`` (values are then held, never extrapolated).
``lookup_rigid`` answers for a chain that must not move (a sensor mounting), static or constant
on ``/tf``; ``dynamic_stamps`` gives the times a moving chain (odometry on ``/tf``) was sampled.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.errors import TransformError
from calibtool.geometry import T_from_xyz_quat, interpolate_T, inv_Ts, pose_error
from calibtool.model import TransformStamped

DEFAULT_TOLERANCE_NS = 100_000_000
#: A chain on ``/tf`` counts as constant when it moves less than this over its common span.
RIGID_TOLERANCE_M = 1e-3
RIGID_TOLERANCE_RAD = float(np.radians(0.1))
_RIGID_SAMPLES = 25


@dataclass(frozen=True)
class RigidLookup:
    """A chain that holds still: ``T_target_source`` (4, 4); ``static`` when every edge on it is
    static; ``dynamic_edges`` the ``/tf`` edges on it (parent, child), each constant; ``spread_m`` /
    ``spread_rad`` the most it moved over their common span (0 for a static chain)."""

    T_target_source: NDArray[np.float64]
    static: bool
    dynamic_edges: tuple[tuple[str, str], ...]
    spread_m: float
    spread_rad: float


@dataclass(frozen=True)
class TfEdge:
    """What the buffer holds on one edge: T_parent_child samples, static or dynamic, and their span (ns)."""

    parent: str
    child: str
    is_static: bool
    count: int
    start_ns: int
    end_ns: int


@dataclass
class _Samples:
    """Samples of one edge; ``freeze`` sorts them into arrays for lookups."""

    is_static: bool = False
    stamps: list[int] = field(default_factory=list)
    poses: list[NDArray[np.float64]] = field(default_factory=list)
    mixed: bool = False
    stamps_ns: NDArray[np.int64] | None = None
    Ts: NDArray[np.float64] | None = None

    def freeze(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(M,) strictly increasing stamps and (M, 4, 4) poses (the last sample of equal stamps wins)."""
        if self.stamps_ns is None or self.Ts is None:
            stamps = np.asarray(self.stamps, dtype=np.int64)
            order = np.argsort(stamps, kind="stable")
            stamps = stamps[order]
            keep = np.r_[stamps[1:] != stamps[:-1], True]
            self.stamps_ns = stamps[keep]
            self.Ts = np.stack(self.poses)[order][keep]
        return self.stamps_ns, self.Ts


class TfBuffer:
    """TF edges from ``/tf`` and ``/tf_static``; see the module docstring for the conventions."""

    def __init__(self, tolerance_ns: int = DEFAULT_TOLERANCE_NS) -> None:
        """``tolerance_ns``: how far outside a dynamic edge's span a lookup still answers (held value)."""
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[tuple[str, str], _Samples] = {}
        self._adjacent: dict[str, set[str]] = {}

    def add(self, transform: TransformStamped) -> None:
        """Add one edge sample ``T_parent_child`` at ``transform.stamp_ns``."""
        key = (transform.parent_frame, transform.child_frame)
        samples = self._edges.get(key)
        if samples is None:
            samples = self._edges[key] = _Samples(is_static=transform.is_static)
            self._adjacent.setdefault(key[0], set()).add(key[1])
            self._adjacent.setdefault(key[1], set()).add(key[0])
        if samples.is_static != transform.is_static:
            samples.mixed = True
            samples.is_static = True
        samples.stamps.append(int(transform.stamp_ns))
        samples.poses.append(T_from_xyz_quat(transform.translation_m, transform.quat_xyzw))
        samples.stamps_ns = samples.Ts = None

    def add_all(self, transforms: Iterable[TransformStamped]) -> None:
        """Add several edge samples."""
        for t in transforms:
            self.add(t)

    def frames(self) -> list[str]:
        """Every frame named by an edge, sorted."""
        return sorted(self._adjacent)

    def edges(self) -> list[TfEdge]:
        """Every edge with its sample count and span, sorted by (parent, child)."""
        out = []
        for (parent, child), s in sorted(self._edges.items()):
            out.append(TfEdge(parent, child, s.is_static, len(s.stamps), min(s.stamps), max(s.stamps)))
        return out

    @property
    def warnings(self) -> list[str]:
        """Inconsistencies of the tree: frames with several parents, edges both static and dynamic."""
        out = []
        parents: dict[str, list[str]] = {}
        for (parent, child), s in sorted(self._edges.items()):
            parents.setdefault(child, []).append(parent)
            if s.mixed:
                out.append(
                    f"TF edge {parent}->{child} is published both static and dynamic; static value used"
                )
        for child, ps in parents.items():
            if len(ps) > 1:
                out.append(
                    f"TF frame {child} has several parents ({', '.join(ps)}); lookups take the shortest chain"
                )
        return out

    def chain(self, target_frame: str, source_frame: str) -> list[str]:
        """Frames from target to source along the tree (raises TransformError when not connected)."""
        for name in (target_frame, source_frame):
            if name not in self._adjacent:
                known = ", ".join(self.frames()) or "none"
                raise TransformError(f"frame {name!r} is not in TF; frames there: {known}")
        previous: dict[str, str | None] = {target_frame: None}
        todo = deque([target_frame])
        while todo:
            frame = todo.popleft()
            if frame == source_frame:
                break
            for nxt in sorted(self._adjacent[frame]):
                if nxt not in previous:
                    previous[nxt] = frame
                    todo.append(nxt)
        if source_frame not in previous:
            raise TransformError(
                f"no TF chain between {target_frame!r} and {source_frame!r}; {target_frame!r} is connected "
                f"to "
                f"{_listing(previous)}, {source_frame!r} to {_listing(self.connected(source_frame))}"
            )
        path: list[str] = [source_frame]
        while (prev := previous[path[-1]]) is not None:
            path.append(prev)
        return path[::-1]

    def connected(self, frame: str, static_only: bool = False) -> set[str]:
        """Frames reachable from ``frame`` (itself included), over every edge or static ones only."""
        seen, todo = {frame}, [frame]
        while todo:
            here = todo.pop()
            for nxt in self._adjacent.get(here, ()):
                if nxt in seen:
                    continue
                if static_only:
                    edge = self._edges.get((here, nxt)) or self._edges[(nxt, here)]
                    if not edge.is_static:
                        continue
                seen.add(nxt)
                todo.append(nxt)
        return seen

    def can_transform(self, target_frame: str, source_frame: str, stamp_ns: int | None = None) -> bool:
        """Whether ``lookup`` would answer."""
        try:
            self.lookup(target_frame, source_frame, stamp_ns)
        except TransformError:
            return False
        return True

    def lookup(
        self, target_frame: str, source_frame: str, stamp_ns: int | None = None
    ) -> NDArray[np.float64]:
        """(4, 4) ``T_target_source`` at ``stamp_ns`` (None: the latest time every dynamic edge covers)."""
        path = self.chain(target_frame, source_frame)
        if stamp_ns is None:
            stamp_ns = self._latest_common(path)
        return self.lookup_many(target_frame, source_frame, [stamp_ns])[0]

    def lookup_many(self, target_frame: str, source_frame: str, stamps_ns: ArrayLike) -> NDArray[np.float64]:
        """(K, 4, 4) ``T_target_source`` at each of ``stamps_ns`` (K,) ns."""
        query = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        path = self.chain(target_frame, source_frame)
        out = np.repeat(np.eye(4)[None], len(query), axis=0)
        for a, b in pairwise(path):
            if (a, b) in self._edges:
                out = out @ self._edge_at(a, b, query)
            else:
                out = out @ inv_Ts(self._edge_at(b, a, query))
        return out

    def path_edges(self, target_frame: str, source_frame: str) -> list[TfEdge]:
        """The edges along ``chain(target, source)``, in that order (each as stored, parent -> child)."""
        path = self.chain(target_frame, source_frame)
        edges = {(e.parent, e.child): e for e in self.edges()}
        return [edges[(a, b)] if (a, b) in edges else edges[(b, a)] for a, b in pairwise(path)]

    def dynamic_stamps(self, target_frame: str, source_frame: str) -> NDArray[np.int64]:
        """(M,) sorted unique stamps ns of the dynamic edges between the two frames, inside the span
        every one of them covers (empty for a static chain or when their spans do not overlap)."""
        dynamic = [e for e in self.path_edges(target_frame, source_frame) if not e.is_static]
        if not dynamic:
            return np.zeros(0, np.int64)
        lo, hi = max(e.start_ns for e in dynamic), min(e.end_ns for e in dynamic)
        stamps = np.unique(np.concatenate([self._edges[(e.parent, e.child)].freeze()[0] for e in dynamic]))
        return stamps[(stamps >= lo) & (stamps <= hi)]

    def lookup_rigid(
        self,
        target_frame: str,
        source_frame: str,
        tolerance_m: float = RIGID_TOLERANCE_M,
        tolerance_rad: float = RIGID_TOLERANCE_RAD,
    ) -> RigidLookup:
        """``T_target_source`` of a chain that must hold still (a mounting), static or on ``/tf``.

        Dynamic edges on the chain are sampled over their common span; raises TransformError when
        the chain is not connected, when those spans do not overlap, or when it moves by more than
        ``tolerance_m`` / ``tolerance_rad`` (a joint or an odometry, not a mounting).
        """
        edges = self.path_edges(target_frame, source_frame)
        dynamic = tuple((e.parent, e.child) for e in edges if not e.is_static)
        if not dynamic:
            return RigidLookup(self.lookup(target_frame, source_frame), True, (), 0.0, 0.0)
        spans = [e for e in edges if not e.is_static]
        lo, hi = max(e.start_ns for e in spans), min(e.end_ns for e in spans)
        names = ", ".join(f"{p}->{c}" for p, c in dynamic)
        if hi < lo:
            raise TransformError(
                f"the /tf edges between {target_frame!r} and {source_frame!r} ({names}) share no common "
                "time; publish the mounting on /tf_static"
            )
        Ts = self.lookup_many(
            target_frame, source_frame, np.linspace(lo, hi, _RIGID_SAMPLES).astype(np.int64)
        )
        errs = np.array([pose_error(T, Ts[0]) for T in Ts])
        d_m, d_rad = (float(v) for v in errs.max(axis=0))
        if d_m > tolerance_m or d_rad > tolerance_rad:
            raise TransformError(
                f"the transform {target_frame} -> {source_frame} on /tf ({names}) moves during the log "
                f"by up to {1e3 * d_m:.1f} mm / {np.degrees(d_rad):.2f} deg (a mounting must stay within "
                f"{1e3 * tolerance_m:.1f} mm / {np.degrees(tolerance_rad):.2f} deg)"
            )
        return RigidLookup(Ts[0], False, dynamic, d_m, d_rad)

    def _edge_at(self, parent: str, child: str, query: NDArray[np.int64]) -> NDArray[np.float64]:
        """(K, 4, 4) T_parent_child at ``query`` (K,), checking the edge's span."""
        samples = self._edges[(parent, child)]
        stamps, Ts = samples.freeze()
        if samples.is_static:
            return np.repeat(Ts[-1:], len(query), axis=0)
        lo, hi = int(stamps[0]), int(stamps[-1])
        bad = (query < lo - self.tolerance_ns) | (query > hi + self.tolerance_ns)
        if bad.any():
            raise TransformError(
                f"TF {parent}->{child} covers {lo / 1e9:.3f} to {hi / 1e9:.3f} s, not "
                f"{int(query[bad][0]) / 1e9:.3f} s (tolerance {self.tolerance_ns / 1e9:.3f} s); "
                "look up a time inside that span"
            )
        clamped = np.clip(query, lo, hi)
        first = max(int(np.searchsorted(stamps, clamped.min(), side="right")) - 1, 0)
        last = min(int(np.searchsorted(stamps, clamped.max(), side="left")) + 1, len(stamps))
        return interpolate_T(stamps[first:last], Ts[first:last], clamped)

    def _latest_common(self, path: list[str]) -> int:
        """Latest stamp all dynamic edges on ``path`` cover (0 when the chain is static)."""
        spans = []
        for a, b in pairwise(path):
            samples = self._edges.get((a, b)) or self._edges[(b, a)]
            if not samples.is_static:
                stamps, _ = samples.freeze()
                spans.append((int(stamps[0]), int(stamps[-1])))
        if not spans:
            return 0
        end = min(s[1] for s in spans)
        if end < max(s[0] for s in spans) - self.tolerance_ns:
            raise TransformError(
                f"the dynamic TF edges between {path[0]!r} and {path[-1]!r} share no common time; "
                "give an explicit stamp"
            )
        return end


def _listing(frames: Iterable[str]) -> str:
    names = sorted(frames)
    return "{" + ", ".join(names) + "}"
