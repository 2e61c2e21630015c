"""Levenberg-Marquardt driven from Python over GTSAM's sparse linear algebra.

Why not ``gtsam.LevenbergMarquardtOptimizer``: with Python ``CustomFactor``s, gtsam 4.3's wheel
spends about 200 us per factor call inside ``optimizer.iterate()`` against 12 us when the same
graph is linearized by ``graph.linearize(values)`` from Python (measured: 4 000 two-pose factors,
1.7 s per iteration against 0.09 s for linearize + solve + error). This loop therefore calls
``linearize`` / ``error`` itself and leaves the sparse work (COLAMD ordering once, multifrontal
Cholesky per trial) to GTSAM. The damping is GTSAM's default: ``lambda * I`` on every variable,
added as unit Jacobian factors; lambda shrinks by ``LAMBDA_FACTOR`` after an accepted step and
grows by it after a rejected one.

Factors that are cheaper to evaluate many at once than one by one through Python callbacks (the
plane factors, ``plane_block.PlaneBlock``) are handed over as ``batched``: they are left out of
``graph``, their cost is added to GTSAM's and their whitened JacobianFactors to its linear
system. The ordering (COLAMD, once) is that of the whole linear system.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import gtsam
import numpy as np

from calibtool.solver.settings import OptimizerSettings

LAMBDA_FACTOR = 10.0
LAMBDA_LOWER_BOUND = 1e-12


@dataclass(frozen=True)
class LMOutcome:
    """The optimized values, whether the cost decrease fell below tolerance, and a reason."""

    values: gtsam.Values
    converged: bool
    iterations: int
    message: str


class BatchedFactors(Protocol):
    """Factors evaluated outside ``graph``: their summed cost and whitened linear factors."""

    def error(self, values: gtsam.Values) -> float: ...

    def linearize(self, values: gtsam.Values) -> list[gtsam.GaussianFactor]: ...


StepHook = Callable[[int, float, gtsam.Values], bool]
"""Sees every accepted step (iteration, cost, values); returning True stops LM as converged."""


def _damped(
    linear: gtsam.GaussianFactorGraph, key_dims: Sequence[tuple[int, int]], lam: float
) -> gtsam.GaussianFactorGraph:
    """The linear system with ``lam * I`` added on every variable."""
    out = gtsam.GaussianFactorGraph()
    out.push_back(linear)
    s = float(np.sqrt(lam))
    for key, dim in key_dims:
        unit = gtsam.noiseModel.Unit.Create(dim)
        out.push_back(gtsam.JacobianFactor(key, s * np.eye(dim), np.zeros(dim), unit))
    return out


def total_error(
    graph: gtsam.NonlinearFactorGraph, batched: Sequence[BatchedFactors], values: gtsam.Values
) -> float:
    """The cost of ``graph`` and ``batched`` at ``values``."""
    return float(graph.error(values)) + sum(b.error(values) for b in batched)


def linearize(
    graph: gtsam.NonlinearFactorGraph, batched: Sequence[BatchedFactors], values: gtsam.Values
) -> gtsam.GaussianFactorGraph:
    """The linear system of ``graph`` and ``batched`` at ``values`` (``batched``'s factors last)."""
    linear = graph.linearize(values)
    for b in batched:
        for f in b.linearize(values):
            linear.push_back(f)
    return linear


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    key_dims: Sequence[tuple[int, int]],
    opt: OptimizerSettings,
    on_step: StepHook | None = None,
    batched: Sequence[BatchedFactors] = (),
) -> LMOutcome:
    """Minimize ``graph.error`` plus ``batched``'s from ``values``; ``key_dims`` lists (key, tangent
    dim) of every variable.

    Converged when an accepted step lowers the cost by less than ``absolute_error_tol`` or
    ``relative_error_tol * cost``, or when no damping up to ``lambda_upper_bound`` lowers it (a
    minimum within numerical precision), or when ``on_step(iteration, cost, values)``, which sees
    every accepted step, returns True.
    Raises ``RuntimeError`` on a non-finite cost.
    """
    cost = total_error(graph, batched, values)
    if not np.isfinite(cost):
        raise RuntimeError(f"initial cost is {cost}")
    ordering: gtsam.Ordering | None = None
    lam = opt.lambda_initial
    for it in range(1, opt.max_iterations + 1):
        linear = linearize(graph, batched, values)
        if ordering is None:
            ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
        while True:
            try:
                delta = _damped(linear, key_dims, lam).optimize(ordering)
            except RuntimeError:  # indeterminate at this damping (e.g. variables whose factors are
                new_cost = np.inf  # all down-weighted): more damping, as for a rejected step
            else:
                candidate = values.retract(delta)
                new_cost = total_error(graph, batched, candidate)
            if np.isfinite(new_cost) and new_cost < cost:
                break
            lam *= LAMBDA_FACTOR
            if lam > opt.lambda_upper_bound:
                return LMOutcome(values, True, it - 1, "no damping lowers the cost further")
        lam = max(lam / LAMBDA_FACTOR, LAMBDA_LOWER_BOUND)
        decrease = cost - new_cost
        values, cost = candidate, new_cost
        if on_step is not None and on_step(it, cost, values):
            return LMOutcome(values, True, it, "step below the caller's tolerance")
        if decrease <= opt.absolute_error_tol or decrease <= opt.relative_error_tol * cost:
            return LMOutcome(values, True, it, "cost decrease below tolerance")
    n = opt.max_iterations
    return LMOutcome(values, False, n, f"did not converge in {n} iterations")
