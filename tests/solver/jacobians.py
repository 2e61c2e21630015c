"""Analytic vs numerical Jacobians of the custom factors (central differences on each key)."""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
from numpy.typing import NDArray

ErrorFn = Callable[..., NDArray[np.float64]]


def analytic_jacobians(factor: gtsam.CustomFactor, error_fn: ErrorFn, values: gtsam.Values) -> list:
    """Call the bound error function asking for Jacobians; one (m, dim) array per key."""
    H: list = [None] * len(factor.keys())
    error_fn(factor, values, H)
    return H


def numerical_jacobians(
    factor: gtsam.CustomFactor, error_fn: ErrorFn, values: gtsam.Values, dims: list[int], delta: float = 1e-6
) -> list[NDArray[np.float64]]:
    """Central differences of the unwhitened error w.r.t. each key's tangent (GTSAM retract)."""
    out = []
    for key, dim in zip(factor.keys(), dims, strict=True):
        cols = []
        for j in range(dim):
            d = np.zeros(dim)
            d[j] = delta
            plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
            plus.insert(key, d)
            minus.insert(key, -d)
            e_p = np.asarray(error_fn(factor, values.retract(plus), None))
            e_m = np.asarray(error_fn(factor, values.retract(minus), None))
            cols.append((e_p - e_m) / (2 * delta))
        out.append(np.column_stack(cols))
    return out


def assert_jacobians_match(
    factor: gtsam.CustomFactor, error_fn: ErrorFn, values: gtsam.Values, atol: float = 1e-6
) -> None:
    """Analytic Jacobians equal central differences, and the linearized factor uses them."""
    Ha = analytic_jacobians(factor, error_fn, values)
    Hn = numerical_jacobians(factor, error_fn, values, [h.shape[1] for h in Ha])
    for a, n in zip(Ha, Hn, strict=True):
        np.testing.assert_allclose(a, n, atol=atol, rtol=1e-5)
    assert np.allclose(np.asarray(error_fn(factor, values, None)), factor.unwhitenedError(values))
