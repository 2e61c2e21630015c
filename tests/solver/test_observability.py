"""Verdicts from data-only information matrices built by hand."""

from __future__ import annotations

import numpy as np

from calibtool.solver.observability import CalibParam, analyse_observability
from calibtool.solver.settings import ObservabilitySettings

CFG = ObservabilitySettings()
TOL_T, TOL_R = 0.005, np.radians(0.1)


def _params() -> list[CalibParam]:
    names = ["x", "y", "z", "roll", "pitch", "yaw"]
    return [CalibParam("kinect", n, TOL_T if k < 3 else TOL_R, 0.2) for k, n in enumerate(names)]


def _info_from_jacobian(J: np.ndarray) -> np.ndarray:
    return J.T @ J


def test_full_rank_precise_information_is_observable() -> None:
    params = _params()
    tol = np.array([p.tolerance for p in params])
    info = np.diag(1.0 / (0.2 * tol) ** 2)
    out = analyse_observability(info, params, 0.2 * tol, CFG)
    assert out.verdicts == ("observable",) * 6
    assert out.descriptions == ()
    assert not out.degenerate
    np.testing.assert_allclose(out.data_sigma, 0.2 * tol)


def test_yaw_coupled_with_y_is_one_unobservable_direction() -> None:
    """Data see x, z, roll, pitch and only y - 0.3 m * yaw: the other combination is free."""
    rng = np.random.default_rng(0)
    params = _params()
    rows = [np.eye(6)[k] * 1e3 for k in (0, 2)] + [np.eye(6)[k] * 1e5 for k in (3, 4)]
    rows.append(np.array([0, 1.0, 0, 0, 0, -0.3]) * 1e3)
    J = np.array(rows) + 1e-9 * rng.normal(size=(5, 6))
    post = np.array([1e-3, 0.1, 1e-3, 1e-5, 1e-5, 0.15])
    out = analyse_observability(_info_from_jacobian(J), params, post, CFG)
    verdict = dict(zip([p.name for p in params], out.verdicts, strict=True))
    assert verdict["y"] == verdict["yaw"] == "unobservable"
    assert verdict["x"] == verdict["z"] == verdict["roll"] == verdict["pitch"] == "observable"
    assert len(out.descriptions) == 1
    text = out.descriptions[0]
    assert text.startswith("kinect: ") and "yaw" in text and " y" in text and "arc" in text
    assert out.degenerate


def test_parameter_without_any_information_is_unobservable_alone() -> None:
    params = _params()
    info = np.diag([1e6, 1e6, 0.0, 1e9, 1e9, 1e9])
    out = analyse_observability(info, params, np.full(6, 1e-3), CFG)
    assert out.verdicts[2] == "unobservable"
    assert np.isinf(out.data_sigma[2])
    assert out.descriptions == ("kinect: z: needs the floor plane in view (planar motion never observes z)",)


def test_relatively_weak_but_absolutely_known_direction_is_not_unobservable() -> None:
    """A common mode 100x weaker than the rest still known to 0.5 tolerance stays observable."""
    params = _params()
    tol = np.array([p.tolerance for p in params])
    u = np.ones(6) / np.sqrt(6)
    V = np.linalg.qr(np.column_stack([u, np.random.default_rng(1).normal(size=(6, 5))]))[0]
    lam = np.array([4.0] + [4e4] * 5)  # normalized information: common mode sigma 0.5 tol
    Ln = (V * lam) @ V.T
    info = Ln / np.outer(tol, tol)
    out = analyse_observability(info, params, 0.5 * tol, CFG)
    assert "unobservable" not in out.verdicts
    assert out.descriptions == ()


def test_weak_parameter_between_the_thresholds() -> None:
    params = _params()
    tol = np.array([p.tolerance for p in params])
    sig = tol * np.array([0.5, 5.0, 0.5, 0.5, 0.5, 0.5])
    out = analyse_observability(np.diag(1 / sig**2), params, sig, CFG)
    assert out.verdicts[1] == "weak" and out.verdicts.count("observable") == 5
    assert not out.degenerate


def test_parameter_decided_by_its_prior_makes_the_result_degenerate() -> None:
    params = _params()
    tol = np.array([p.tolerance for p in params])
    post = 0.5 * tol
    post[5] = 0.19  # prior sigma 0.2
    out = analyse_observability(np.diag(1 / (0.5 * tol) ** 2), params, post, CFG)
    assert out.degenerate and out.prior_dominated.tolist() == [False] * 5 + [True]
