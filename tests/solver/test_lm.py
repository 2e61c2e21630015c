"""The Levenberg-Marquardt loop over GTSAM's sparse solver."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
import pytest

from calibtool.solver import lm as lm_module
from calibtool.solver.lm import levenberg_marquardt
from calibtool.solver.settings import OptimizerSettings


def _range_error(target: float, this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
    """Nonlinear 1-D factor: |x| - target on a 2-D vector x."""
    x = values.atVector(this.keys()[0])
    r = np.linalg.norm(x)
    if H is not None:
        H[0] = (x / r).reshape(1, 2)
    return np.array([r - target])


def _graph() -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 0.01), [0], partial(_range_error, 2.0)))
    g.add(gtsam.PriorFactorVector(0, np.array([0.5, 0.5]), gtsam.noiseModel.Isotropic.Sigma(2, 10.0)))
    return g


def test_lm_reaches_the_minimum_and_reports_each_step() -> None:
    g = _graph()
    v = gtsam.Values()
    v.insert(0, np.array([3.0, 0.1]))
    steps: list[tuple[int, float]] = []
    out = levenberg_marquardt(
        g, v, [(0, 2)], OptimizerSettings(), lambda i, c, _: steps.append((i, c)) is not None
    )
    assert out.converged
    x = out.values.atVector(0)
    assert abs(np.linalg.norm(x) - 2.0) < 1e-4
    assert abs(x[0] - x[1]) < 0.05  # the weak prior pulls towards the diagonal
    costs = [c for _, c in steps]
    assert costs == sorted(costs, reverse=True) and [i for i, _ in steps] == list(range(1, len(steps) + 1))


def test_lm_stops_at_the_iteration_budget() -> None:
    v = gtsam.Values()
    v.insert(0, np.array([30.0, 0.1]))
    out = levenberg_marquardt(_graph(), v, [(0, 2)], OptimizerSettings(max_iterations=1))
    assert not out.converged and out.iterations == 1 and "did not converge" in out.message


def test_lm_stops_when_the_step_hook_says_so() -> None:
    v = gtsam.Values()
    v.insert(0, np.array([30.0, 0.1]))
    seen: list[int] = []

    def hook(i: int, c: float, _: gtsam.Values) -> bool:
        seen.append(i)
        return i == 2

    out = levenberg_marquardt(_graph(), v, [(0, 2)], OptimizerSettings(), hook)
    assert out.converged and out.iterations == 2 and seen == [1, 2]
    assert "caller" in out.message


def test_an_indeterminate_step_is_retried_with_more_damping(monkeypatch: pytest.MonkeyPatch) -> None:
    """GTSAM raises on a singular damped system (variables whose factors are all down-weighted);
    LM treats it as a rejected step and damps more instead of failing."""
    real = lm_module._damped
    lambdas: list[float] = []

    class Singular:
        def optimize(self, ordering: gtsam.Ordering) -> gtsam.VectorValues:
            raise RuntimeError("Indeterminant linear system detected while working near variable 0")

    def damped(linear, key_dims, lam):  # type: ignore[no-untyped-def]
        lambdas.append(lam)
        return Singular() if len(lambdas) <= 2 else real(linear, key_dims, lam)

    monkeypatch.setattr(lm_module, "_damped", damped)
    v = gtsam.Values()
    v.insert(0, np.array([3.0, 0.1]))
    out = levenberg_marquardt(_graph(), v, [(0, 2)], OptimizerSettings())
    assert out.converged and abs(np.linalg.norm(out.values.atVector(0)) - 2.0) < 1e-4
    assert lambdas[1] == 10 * lambdas[0] and lambdas[2] == 10 * lambdas[1]
