"""Observability verdicts from the information the data alone gives the calibration (numpy only).

Input: the (n, n) marginal information of the calibration parameters with their priors removed
(Schur complement of the data-only Hessian), in user units. Steps:

1. normalize by the tolerances: ``Ln = D L D``, ``D = diag(tol)`` (information 1 = sigma of 1 tol);
2. a parameter whose normalized information is below ``1 / unobservable_ratio^2`` is unobservable
   on its own;
3. eigen-analysis of the rest after Maye's column normalization: ``C = S Ln S`` with
   ``S = diag(Ln)^-1/2`` is the information of the column-normalized Jacobian. An eigenvector
   ``u = S v`` whose normalized information ``mu / |u|^2`` is below ``1 / unobservable_ratio^2`` is an
   unobservable direction. Maye's rank test (singular value ``sqrt(mu) <= sqrt(mu_max) * n *
   rank_tolerance``) alone also flags directions that are only weak *relative* to the best-known
   ones (e.g. the common yaw of sensors that share planes, known to 0.1 degree while their relative
   yaw is known to 0.001 degree), so its directions are reported as 'weak' when they miss one
   tolerance and ignored otherwise;
4. data-only sigma of each parameter from the pseudo-inverse over the informative directions:
   above ``unobservable_ratio`` tolerances 'unobservable', above ``weak_ratio`` 'weak'. Parameters
   taking part in an unobservable (weak) direction are at least 'unobservable' ('weak').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.solver.results import Verdict
from calibtool.solver.settings import ObservabilitySettings

_HINTS: dict[str, str] = {
    "x": "drive two or more curvatures (arcs and turns in place, e.g. a figure-eight)",
    "y": "drive two or more curvatures (arcs and turns in place, e.g. a figure-eight)",
    "z": "needs the floor plane in view (planar motion never observes z)",
    "roll": "needs the floor plane in view (or turning with planes in view)",
    "pitch": "needs the floor plane in view (or turning with planes in view)",
    "yaw": "drive an arc or turn in place",
    "linear_scale": "drive straight segments with planes in view",
    "left_wheel_radius_m": "drive straight segments with planes in view",
    "right_wheel_radius_m": "drive straight segments with planes in view",
    "angular_scale": "turn in place or drive arcs with planes in view",
    "curvature_radpm": "drive straight segments with planes in view",
    "track_width_m": "turn in place or drive arcs with planes in view",
    "time_offset_s": "turn both ways (and change speed) with planes in view: a clock offset shows only "
    "under rotation or acceleration",
}


@dataclass(frozen=True)
class CalibParam:
    """One calibration parameter: group (sensor name or 'odometry'), name, tolerance, prior sigma;
    ``fixed``: held at its start (by the config, or because the sensor cannot see it: verdict
    'not_estimated', left out of the analysis), ``reason`` why."""

    group: str
    name: str
    tolerance: float
    prior_sigma: float
    fixed: bool = False
    reason: str = ""

    @property
    def label(self) -> str:
        """``'<group>.<name>'``."""
        return f"{self.group}.{self.name}"


@dataclass(frozen=True, eq=False)
class ObservabilityResult:
    """Verdict per parameter, data-only sigma (n,) in user units, unobservable directions.

    directions: (k, n) unit vectors in tolerance-normalized parameter space; descriptions: words.
    prior_dominated: (n,) posterior sigma above ``prior_dominance_ratio`` of the prior sigma.
    """

    verdicts: tuple[Verdict, ...]
    data_sigma: NDArray[np.float64]
    directions: NDArray[np.float64]
    descriptions: tuple[str, ...]
    prior_dominated: NDArray[np.bool_]

    @property
    def degenerate(self) -> bool:
        """Some parameter is unobservable or was decided by its prior."""
        return bool(any(v == "unobservable" for v in self.verdicts) or self.prior_dominated.any())


def analyse_observability(
    info_data: NDArray[np.float64],
    params: list[CalibParam],
    posterior_sigma: NDArray[np.float64],
    cfg: ObservabilitySettings,
) -> ObservabilityResult:
    """Verdicts from data-only information (n, n) in user units (see module doc)."""
    fixed = np.array([p.fixed for p in params], bool)
    if fixed.any():
        return _with_fixed(info_data, params, posterior_sigma, cfg, fixed)
    n = len(params)
    tol = np.array([p.tolerance for p in params])
    Ln = tol[:, None] * (0.5 * (info_data + info_data.T)) * tol[None, :]
    floor = 1.0 / cfg.unobservable_sigma_ratio**2
    diag = np.diag(Ln).copy()
    alive = diag > floor
    sigma_n = np.full(n, np.inf)
    unobs: list[NDArray[np.float64]] = []
    weak: list[tuple[NDArray[np.float64], float]] = []
    idx = np.flatnonzero(alive)
    if len(idx):
        sigma_n[idx], u_dirs, w_dirs = _spectral(Ln[np.ix_(idx, idx)], diag[idx], n, cfg)
        unobs += [_embed(u_sub, idx, n) for u_sub in u_dirs]
        weak = [(_embed(u_sub, idx, n), s) for u_sub, s in w_dirs]
    in_unobs = _participants(unobs, n, cfg.participation) | ~alive
    in_weak = _participants([u for u, _ in weak], n, cfg.participation)
    verdicts = tuple(_verdict(sigma_n[j], in_unobs[j], in_weak[j], cfg) for j in range(n))
    texts = _no_information_descriptions(np.flatnonzero(~alive), params)
    texts += _unique_descriptions([(u, None) for u in unobs] + list(weak), params, cfg.participation)
    prior = np.array([p.prior_sigma for p in params])
    return ObservabilityResult(
        verdicts=verdicts,
        data_sigma=sigma_n * tol,
        directions=np.array(unobs + [u for u, _ in weak]).reshape(-1, n),
        descriptions=tuple(texts),
        prior_dominated=posterior_sigma > cfg.prior_dominance_ratio * prior,
    )


def _with_fixed(
    info_data: NDArray[np.float64],
    params: list[CalibParam],
    posterior_sigma: NDArray[np.float64],
    cfg: ObservabilitySettings,
    fixed: NDArray[np.bool_],
) -> ObservabilityResult:
    """The analysis over the estimated parameters (Schur complement of the fixed ones' information
    would count a held value as known: they are conditioned on instead), verdict 'not_estimated'
    for the fixed ones."""
    n = len(params)
    free = np.flatnonzero(~fixed)
    sub = analyse_observability(
        info_data[np.ix_(free, free)], [params[j] for j in free], posterior_sigma[free], cfg
    )
    verdicts: list[Verdict] = ["not_estimated"] * n
    for k, j in enumerate(free):
        verdicts[j] = sub.verdicts[k]
    data_sigma = np.zeros(n)
    data_sigma[free] = sub.data_sigma
    dirs = np.zeros((len(sub.directions), n))
    dirs[:, free] = sub.directions
    prior_dominated = np.zeros(n, bool)
    prior_dominated[free] = sub.prior_dominated
    return ObservabilityResult(tuple(verdicts), data_sigma, dirs, sub.descriptions, prior_dominated)


def _embed(u_sub: NDArray[np.float64], idx: NDArray[np.int64], n: int) -> NDArray[np.float64]:
    u = np.zeros(n)
    u[idx] = u_sub
    return u


def _spectral(
    Ln: NDArray[np.float64], diag: NDArray[np.float64], n: int, cfg: ObservabilitySettings
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]], list[tuple[NDArray[np.float64], float]]]:
    """Column-normalized eigen-analysis of the parameters with some information.

    Returns the data-only sigmas (tolerance units) from the pseudo-inverse over the informative
    directions, the unobservable directions (normalized information below the floor) and the
    weak ones (Maye's rank test flags them and they miss one tolerance), with their sigma.
    """
    floor = 1.0 / cfg.unobservable_sigma_ratio**2
    s = 1.0 / np.sqrt(diag)
    mu, V = np.linalg.eigh(s[:, None] * Ln * s[None, :])
    mu = np.clip(mu, 0.0, None)
    U = s[:, None] * V
    norms = np.linalg.norm(U, axis=0)
    info_along = mu / norms**2
    unobservable = info_along <= floor
    rank_null = np.sqrt(mu) <= np.sqrt(mu.max()) * n * cfg.rank_tolerance
    weak = rank_null & ~unobservable & (info_along < 1.0 / cfg.weak_sigma_ratio**2)
    keep = ~unobservable
    cov_c = (V[:, keep] / mu[keep]) @ V[:, keep].T
    sigma = np.sqrt(np.clip(np.diag(cov_c), 0.0, None)) * s
    unobs_dirs = [U[:, k] / norms[k] for k in np.flatnonzero(unobservable)]
    weak_dirs = [(U[:, k] / norms[k], float(1.0 / np.sqrt(info_along[k]))) for k in np.flatnonzero(weak)]
    return sigma, unobs_dirs, weak_dirs


def _no_information_descriptions(idx: NDArray[np.int64], params: list[CalibParam]) -> list[str]:
    """One line per group for the parameters the data say nothing about."""
    texts = []
    for group in dict.fromkeys(params[j].group for j in idx):
        names = [params[j].name for j in idx if params[j].group == group]
        if len(names) == sum(p.group == group for p in params):
            texts.append(f"{group}: no data constrain it: check that its measurements reach the solver")
            continue
        hints = "; ".join(dict.fromkeys(_HINTS.get(nm, "add motion that excites it") for nm in names))
        texts.append(f"{group}: {', '.join(names)}: {hints}")
    return texts


def _unique_descriptions(
    dirs: list[tuple[NDArray[np.float64], float | None]], params: list[CalibParam], participation: float
) -> list[str]:
    """One description per set of participating parameters (a 2-D null space reads once)."""
    seen: set[frozenset[int]] = set()
    texts = []
    for u, sigma_tol in dirs:
        key = frozenset(np.flatnonzero(np.abs(u) >= participation * np.abs(u).max()).tolist())
        if key not in seen:
            seen.add(key)
            texts.append(describe_direction(u, params, participation, sigma_tol=sigma_tol))
    return texts


def _participants(dirs: list[NDArray[np.float64]], n: int, participation: float) -> NDArray[np.bool_]:
    out = np.zeros(n, bool)
    for u in dirs:
        out |= np.abs(u) >= participation * np.abs(u).max()
    return out


def _verdict(sigma_tol: float, in_unobs: bool, in_weak: bool, cfg: ObservabilitySettings) -> Verdict:
    if in_unobs or not np.isfinite(sigma_tol) or sigma_tol > cfg.unobservable_sigma_ratio:
        return "unobservable"
    if in_weak or sigma_tol > cfg.weak_sigma_ratio:
        return "weak"
    return "observable"


def describe_direction(
    u: NDArray[np.float64], params: list[CalibParam], participation: float, sigma_tol: float | None = None
) -> str:
    """Words for a direction ``u`` (n,): 'kinect: yaw coupled with y: drive an arc or turn in place'.

    A weak direction (``sigma_tol`` given, its data-only sigma in tolerances) says so after the names.
    """
    mag = np.abs(u)
    order = [j for j in np.argsort(-mag, kind="stable") if mag[j] >= participation * mag.max()]
    groups = list(dict.fromkeys(params[j].group for j in order))
    if len(groups) == 1:
        names = [params[j].name for j in order]
        head = f"{groups[0]}: {names[0]}" + (f" coupled with {', '.join(names[1:])}" if names[1:] else "")
    else:
        per_group = {g: "/".join(params[j].name for j in order if params[j].group == g) for g in groups}
        head = ", ".join(f"{g} {names}" for g, names in per_group.items()) + " move together"
    if sigma_tol is not None:
        head += f" (weak, {sigma_tol:.1f} tolerances)"
    hints = list(dict.fromkeys(_HINTS.get(params[j].name, "add motion that excites it") for j in order))
    return f"{head}: {'; '.join(hints)}"
