"""Beam search over primitive sequences in belief space, and the costs it compares them by.

Every sequence of up to ``horizon`` primitives is a node; a node's children extend it by one
primitive, sharing its :class:`~calibtool.planning.predict.DriveState` (the prefix's work is done
once). A node is scored by the cost it removes per second of driving,
``(J(root) - J(node) - time_weight_per_s * t_node) / (t_node + overhead_s)``; the ``beam_width``
best of each depth are extended, and up to ``EXPLORE_KEPT`` explore candidates (transits to a
mapped wall, whose gain comes from the primitives driven after them) besides. The plan is the
shortest sequence predicted to bring every estimated parameter within its tolerance when one
exists, else the best-scoring one. Costs are functions of the
tolerance-normalized calibration covariance ``D^-1 C D^-1`` (``D = diag(tolerances)``) over the
estimated parameters, so they do not depend on units:

- ``worst`` (default): the largest normalized sigma, plus a tenth of the mean excess over
  tolerance of all of them (so that a drive that cannot move the worst parameter still tells the
  others apart);
- ``det``: the original proposal's determinant, as ``log det`` of the normalized covariance per
  parameter;
- ``trace``: the mean normalized variance.

The driving-time term ``time_weight_per_s * t`` counts as cost in every score. The outcome is
``no_gain`` only when the best drive removes less than ``NO_GAIN_FRACTION`` of the cost above
convergence AND no drive removes that fraction of any parameter's normalized sigma beyond its
tolerance: a worst parameter nothing reachable can move does not stop the others from being
planned for.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibtool.planning.predict import (
    DrivePath,
    DriveState,
    MeasurementModel,
    calibration_covariance_user,
    extend,
    initial_state,
)

NO_GAIN_FRACTION = 0.01
"""A best drive removing less than this fraction of the cost above convergence counts as no gain."""
EXPLORE_KEPT = 2
"""Explore candidates (transits) kept per depth beside the ``beam_width`` best, by score."""
STUCK_RATIO = 3.0
"""A parameter beyond this many tolerances that no first primitive moves calls for transits."""


def normalized_sigma(cov_user: NDArray[np.float64], tolerances: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) sigma / tolerance of each parameter."""
    return np.sqrt(np.clip(np.diag(cov_user), 0.0, None)) / tolerances


def cost_value(
    name: str, cov_user: NDArray[np.float64], tolerances: NDArray[np.float64], estimated: NDArray[np.bool_]
) -> float:
    """The cost ``name`` (see the module docstring) of a user-unit covariance."""
    idx = np.flatnonzero(estimated)
    r = normalized_sigma(cov_user, tolerances)[idx]
    if name == "worst":
        return float(r.max() + 0.1 * np.mean(np.maximum(r - 1.0, 0.0)))
    if name == "trace":
        return float(np.mean(r**2))
    if name == "det":
        D = 1.0 / tolerances[idx]
        C = cov_user[np.ix_(idx, idx)] * D[:, None] * D[None, :]
        sign, logdet = np.linalg.slogdet(0.5 * (C + C.T))
        return float(logdet / len(idx)) if sign > 0 else float("inf")
    raise ValueError(f"unknown cost {name!r}")


def converged(sigma_norm: NDArray[np.float64], estimated: NDArray[np.bool_]) -> bool:
    """Every estimated parameter's sigma within its tolerance."""
    return bool(np.all(sigma_norm[estimated] <= 1.0))


@dataclass(frozen=True, eq=False)
class Candidate:
    """One primitive from a node's end: label, motion-file items, its path in odom, its length."""

    label: str
    items: tuple[dict[str, Any], ...]
    path: DrivePath
    distance_m: float
    explore: bool = False
    """A transit (:mod:`calibtool.planning.transit`): kept for the next depth whatever its own score
    (up to EXPLORE_KEPT of them), since its gain comes from what is driven after it."""


ExpandFn = Callable[[NDArray[np.float64], float], Sequence[Candidate]]
"""Candidates from an end pose (4, 4) with the time already driven (collision-free, in limits)."""
ExtendMany = Callable[[list[tuple[DriveState, DrivePath]]], list[DriveState]]
"""Predicted states of many (prefix state, next path) pairs, in order (in parallel, say)."""


@dataclass(frozen=True, eq=False)
class Node:
    """A primitive sequence with its predicted belief."""

    state: DriveState
    cost: float
    sigma_user: NDArray[np.float64]
    labels: tuple[str, ...] = ()
    items: tuple[dict[str, Any], ...] = ()
    paths: tuple[DrivePath, ...] = ()
    distance_m: float = 0.0
    steps: tuple[tuple[str, float, NDArray[np.float64]], ...] = ()
    explore: bool = False
    n_items: tuple[int, ...] = ()
    """Motion-file items of each primitive, in order."""

    @property
    def duration_s(self) -> float:
        return self.state.t_end_s


@dataclass(frozen=True, eq=False)
class SearchResult:
    """The root (now), the chosen plan, how many sequences were evaluated, and the outcome:
    'plan', 'converged' (nothing to drive) or 'no_gain'."""

    status: str
    root: Node
    best: Node
    evaluated: int
    nodes: list[Node] = field(default_factory=list)


def search(
    model: MeasurementModel,
    expand: ExpandFn,
    *,
    cost: str,
    horizon: int,
    beam_width: int,
    budget_s: float,
    time_weight_per_s: float,
    overhead_s: float = 5.0,
    extend_many: ExtendMany | None = None,
    stop_sigma_ratio: float = 1.0,
    explore: Callable[[NDArray[np.float64]], Sequence[Candidate]] | None = None,
) -> SearchResult:
    """The next drive by beam search (see the module docstring); ``overhead_s`` is added to every
    drive's duration when scoring gain per second (recording, saving and solving a log: without
    it a primitive of a second would win on a sliver of gain); ``extend_many`` evaluates the
    children of a depth (default: one after another in this process); ``stop_sigma_ratio``: the
    search aims at, and calls converged, every sigma within that fraction of its tolerance;
    ``explore``: explore candidates (transits) from the start pose, evaluated beside the first
    primitives only when those leave some parameter :func:`stuck`, and extended by the next."""
    if extend_many is None:

        def extend_many(pairs: list[tuple[DriveState, DrivePath]]) -> list[DriveState]:
            return [extend(model, st, path) for st, path in pairs]

    b = model.belief
    tol, est = b.tolerances * stop_sigma_ratio, b.estimated

    def node_of(state: DriveState, parent: Node | None, cand: Candidate | None) -> Node:
        cov = calibration_covariance_user(model, state)
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        j = cost_value(cost, cov, tol, est)
        if parent is None or cand is None:
            return Node(state, j, sig)
        return Node(
            state,
            j,
            sig,
            (*parent.labels, cand.label),
            parent.items + cand.items,
            (*parent.paths, cand.path),
            parent.distance_m + cand.distance_m,
            (*parent.steps, (cand.label, state.t_end_s, sig)),
            cand.explore,
            (*parent.n_items, len(cand.items)),
        )

    root = node_of(initial_state(model), None, None)
    if converged(root.sigma_user / tol, est):
        return SearchResult("converged", root, root, 0)
    beam, evaluated, all_nodes = [root], 0, []
    for depth in range(horizon):
        todo = [
            (node, cand)
            for node in beam
            for cand in expand(node.state.T_end, node.duration_s)
            if node.duration_s + float(cand.path.t_s[-1]) <= budget_s
        ]
        states = extend_many([(node.state, cand.path) for node, cand in todo])
        children = [node_of(st, node, cand) for st, (node, cand) in zip(states, todo, strict=True)]
        if depth == 0 and explore is not None and horizon > 1 and stuck(root, children, tol, est):
            far = [(root, c) for c in explore(root.state.T_end) if float(c.path.t_s[-1]) <= budget_s]
            far_states = extend_many([(root.state, c.path) for _, c in far])
            children += [node_of(st, root, c) for st, (_, c) in zip(far_states, far, strict=True)]
        evaluated += len(children)
        if not children:
            break
        all_nodes += children
        children.sort(key=lambda n: -_score(root, n, time_weight_per_s, overhead_s))
        open_ = [n for n in children if not converged(n.sigma_user / tol, est)]
        beam = open_[:beam_width]
        beam += [n for n in open_[beam_width:] if n.explore][:EXPLORE_KEPT]
        if not beam:
            break
    if not all_nodes:
        return SearchResult("no_gain", root, root, evaluated, all_nodes)
    done = [n for n in all_nodes if converged(n.sigma_user / tol, est)]
    if done:
        best = min(done, key=lambda n: (n.duration_s, n.cost))
        return SearchResult("plan", root, best, evaluated, all_nodes)
    best = max(all_nodes, key=lambda n: _score(root, n, time_weight_per_s, overhead_s))
    floor = cost_value(cost, np.diag(tol**2), tol, est)  # every parameter exactly at its tolerance
    little = root.cost - best.cost <= NO_GAIN_FRACTION * max(root.cost - floor, 1e-12)
    if little and not _moves_the_rest(root, all_nodes, tol, est):
        return SearchResult("no_gain", root, best, evaluated, all_nodes)
    return SearchResult("plan", root, best, evaluated, all_nodes)


def stuck(root: Node, children: Sequence[Node], tol: NDArray[np.float64], est: NDArray[np.bool_]) -> bool:
    """Some parameter beyond STUCK_RATIO tolerances that no child moves by ``NO_GAIN_FRACTION`` of
    its excess: the primitives from here cannot reach what would determine it."""
    r0 = root.sigma_user[est] / tol[est]
    far = r0 > STUCK_RATIO
    if not far.any():
        return False
    if not children:
        return True
    r = np.array([n.sigma_user[est] / tol[est] for n in children])[:, far]
    gain = (r0[far][None, :] - r) / (r0[far][None, :] - 1.0)
    return bool(np.any(gain.max(axis=0) < NO_GAIN_FRACTION))


def _moves_the_rest(root: Node, nodes: list[Node], tol: NDArray[np.float64], est: NDArray[np.bool_]) -> bool:
    """Some drive removes at least ``NO_GAIN_FRACTION`` of some parameter's normalized sigma beyond
    its tolerance, though not of the cost: the parameter a cost like ``worst`` looks at cannot be
    moved from here (say, a camera with no plane in its range), while others can."""
    r0 = root.sigma_user[est] / tol[est]
    above = r0 > 1.0
    if not above.any():
        return False
    for n in nodes:
        r = n.sigma_user[est] / tol[est]
        if np.any((r0[above] - r[above]) >= NO_GAIN_FRACTION * (r0[above] - 1.0)):
            return True
    return False


def _score(root: Node, n: Node, time_weight_per_s: float, overhead_s: float) -> float:
    """Cost removed per second of driving (plus the overhead), the driving-time term as cost."""
    return (root.cost - n.cost - time_weight_per_s * n.duration_s) / (n.duration_s + overhead_s)
