"""Bias-corrected integration of wheel odometry between keyframes (numpy only, vectorized).

Every sub-step ``k`` becomes a planar twist ``xi_k = (vx, vy, w)`` (metres, metres, radians) from its
raw increment and the bias vector Omega (``problem.py`` gives the two models of ``docs/formats.md``).
Its motion is the SE(2) exponential ``(Rot(w), V(w) [vx, vy])`` with
``V(w) = [[a, -b], [b, a]]``, ``a = sin(w)/w``, ``b = (1 - cos(w))/w``. An interval's motion is the
exact product of its sub-steps: heading ``theta = sum w_k`` and translation
``t = sum_k Rot(theta_<k) V(w_k) v_k`` where ``theta_<k`` is the heading before sub-step k. Both
and their derivatives with respect to Omega are prefix sums, so all intervals of a log are
integrated at once. Results are cached per Omega value, since every odometry factor of a log
evaluates the same Omega during one linearization.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.solver.settings import OdometryNoise

_SMALL_ANGLE_RAD = 1e-4
_CACHE_SIZE = 4


@dataclass(frozen=True, eq=False)
class PlanarMotion:
    """Integrated planar motion of every interval of a log, in the interval's starting base frame.

    theta: (I,) heading change, rad. t: (I, 2) translation, m. dtheta: (I, n) d theta / d Omega.
    dt: (I, 2, n) d t / d Omega.
    """

    theta: NDArray[np.float64]
    t: NDArray[np.float64]
    dtheta: NDArray[np.float64]
    dt: NDArray[np.float64]


def corrected_twists(
    model: str,
    increments: NDArray[np.float64],
    omega: NDArray[np.float64],
    excited: NDArray[np.bool_] | None = None,
    track_width_m: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Planar twists (N, 3) ``[vx_m, vy_m, w_rad]`` of raw sub-steps and their Jacobian (N, 3, n).

    ``twist_scale``: increments (N, 3) ``[d_fwd, d_lat, d_theta]``, omega ``[s_lin, s_ang, c_radpm]``.
    ``diff_drive``: increments (N, 2) ``[dphi_L, dphi_R]``, omega ``[r_L_m, r_R_m, track_m]``.
    excited: (N, 2) for ``twist_scale``: whether the sub-step's interval moved (column 0) and turned
    (column 1) clearly beyond the odometry noise; where not, the raw increment is taken unscaled
    (see :func:`excitation`). None: every sub-step is scaled.
    track_width_m: ``twist_scale`` only; when given, the unequal wheel radii behind the curvature
    bias also move the base forward by ``c_radpm * track_width_m**2 / 4`` metres per radian turned
    (docs/formats.md). None: no such term.
    """
    inc = np.asarray(increments, float)
    n = len(inc)
    if model == "twist_scale":
        s_lin, s_ang, curv = omega
        lin = np.ones(n, bool) if excited is None else excited[:, 0]
        ang = np.ones(n, bool) if excited is None else excited[:, 1]
        d_fwd = np.where(lin, inc[:, 0], 0.0)  # the curvature bias acts per metre actually driven
        drift_m = 0.0 if track_width_m is None else 0.25 * track_width_m**2 * inc[:, 2]
        xi = np.column_stack(
            [
                np.where(lin, s_lin, 1.0) * inc[:, 0] + curv * drift_m,
                np.where(lin, s_lin, 1.0) * inc[:, 1],
                np.where(ang, s_ang, 1.0) * inc[:, 2] + curv * d_fwd,
            ]
        )
        J = np.zeros((n, 3, 3))
        J[:, 0, 0] = d_fwd
        J[:, 0, 2] = drift_m
        J[:, 1, 0] = np.where(lin, inc[:, 1], 0.0)
        J[:, 2, 1] = np.where(ang, inc[:, 2], 0.0)
        J[:, 2, 2] = d_fwd
        return xi, J
    if model == "diff_drive":
        r_l, r_r, track = omega
        phi_l, phi_r = inc[:, 0], inc[:, 1]
        fwd = 0.5 * (r_l * phi_l + r_r * phi_r)
        w = (r_r * phi_r - r_l * phi_l) / track
        xi = np.column_stack([fwd, np.zeros(n), w])
        J = np.zeros((n, 3, 3))
        J[:, 0, 0] = 0.5 * phi_l
        J[:, 0, 1] = 0.5 * phi_r
        J[:, 2, 0] = -phi_l / track
        J[:, 2, 1] = phi_r / track
        J[:, 2, 2] = -w / track
        return xi, J
    raise ValueError(f"unknown odometry model {model!r}")


def _se2_v_coeffs(w: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """a(w) = sin w / w, b(w) = (1 - cos w) / w and their derivatives, series near 0."""
    small = np.abs(w) < _SMALL_ANGLE_RAD
    ws = np.where(small, 1.0, w)
    s, c = np.sin(ws), np.cos(ws)
    w2 = w * w
    a = np.where(small, 1.0 - w2 / 6.0, s / ws)
    b = np.where(small, w / 2.0 - w * w2 / 24.0, (1.0 - c) / ws)
    da = np.where(small, -w / 3.0 + w * w2 / 30.0, (ws * c - s) / (ws * ws))
    db = np.where(small, 0.5 - w2 / 8.0, (ws * s - (1.0 - c)) / (ws * ws))
    return a, b, da, db


def _segment_exclusive_cumsum(x: NDArray[np.float64], starts: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-segment exclusive prefix sum of x (N, ...) over segments beginning at ``starts``."""
    incl = np.cumsum(x, axis=0)
    excl = incl - x
    seg = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(x))))
    return excl - excl[starts][seg]


class OdometryIntegrator:
    """Integrates all intervals of one log for a given Omega, with d/dOmega, cached per Omega."""

    def __init__(
        self,
        model: str,
        increments: Sequence[NDArray[np.float64]],
        excited: NDArray[np.bool_] | None = None,
        track_width_m: float | None = None,
    ) -> None:
        """``increments``: one (K_i, 3) or (K_i, 2) array per interval, K_i >= 1 (see module doc).

        excited: (I, 2) per interval, see :func:`excitation` (None: every interval is scaled).
        track_width_m: ``twist_scale``'s turn drift, see :func:`corrected_twists`.
        """
        self.model = model
        self.track_width_m = track_width_m
        lengths = np.array([len(a) for a in increments], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self._flat = np.concatenate([np.asarray(a, float) for a in increments], axis=0)
        self._excited = None if excited is None else np.repeat(np.asarray(excited, bool), lengths, axis=0)
        self._cache: OrderedDict[bytes, PlanarMotion] = OrderedDict()

    @property
    def n_intervals(self) -> int:
        """Number of intervals I."""
        return len(self._starts)

    def integrate(self, omega: NDArray[np.float64]) -> PlanarMotion:
        """The :class:`PlanarMotion` of every interval for bias vector ``omega`` (n,)."""
        omega = np.asarray(omega, float)
        key = omega.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        out = self._integrate(omega)
        self._cache[key] = out
        if len(self._cache) > _CACHE_SIZE:
            self._cache.popitem(last=False)
        return out

    def _integrate(self, omega: NDArray[np.float64]) -> PlanarMotion:
        xi, J = corrected_twists(self.model, self._flat, omega, self._excited, self.track_width_m)
        v, w = xi[:, :2], xi[:, 2]
        dv, dw = J[:, :2, :], J[:, 2, :]
        a, b, da, db = _se2_v_coeffs(w)
        # sub-step translation t_k = V(w) v and its derivative (N, 2, n)
        t_k = np.column_stack([a * v[:, 0] - b * v[:, 1], b * v[:, 0] + a * v[:, 1]])
        dV_v = np.column_stack([da * v[:, 0] - db * v[:, 1], db * v[:, 0] + da * v[:, 1]])
        dt_k = (
            a[:, None, None] * dv
            + b[:, None, None] * np.stack([-dv[:, 1], dv[:, 0]], axis=1)
            + dV_v[:, :, None] * dw[:, None, :]
        )
        th_before = _segment_exclusive_cumsum(w, self._starts)
        dth_before = _segment_exclusive_cumsum(dw, self._starts)
        c, s = np.cos(th_before), np.sin(th_before)
        rot_t = np.column_stack([c * t_k[:, 0] - s * t_k[:, 1], s * t_k[:, 0] + c * t_k[:, 1]])
        # d/dOmega [Rot(th) t_k] = Rot(th) (dt_k + Jm t_k dth), Jm = [[0, -1], [1, 0]]
        inner = dt_k + np.stack([-t_k[:, 1], t_k[:, 0]], axis=1)[:, :, None] * dth_before[:, None, :]
        rot_inner = np.stack(
            [
                c[:, None] * inner[:, 0] - s[:, None] * inner[:, 1],
                s[:, None] * inner[:, 0] + c[:, None] * inner[:, 1],
            ],
            axis=1,
        )
        return PlanarMotion(
            theta=np.add.reduceat(w, self._starts),
            t=np.add.reduceat(rot_t, self._starts, axis=0),
            dtheta=np.add.reduceat(dw, self._starts, axis=0),
            dt=np.add.reduceat(rot_inner, self._starts, axis=0),
        )


def excitation(
    model: str,
    increments: Sequence[NDArray[np.float64]],
    omega: NDArray[np.float64],
    noise: OdometryNoise,
    n_sigma: float = 3.0,
) -> NDArray[np.bool_] | None:
    """(I, 2) which intervals moved (column 0) and turned (column 1) by more than ``n_sigma`` sigmas.

    A scale fitted to increments that are mostly noise is biased towards 0 (errors in the
    regressor: on a straight drive the reported heading changes are noise, and shrinking them fits
    best), so for ``twist_scale`` the scales act only on intervals with real motion. None for
    ``diff_drive``, whose radii act on both the distance and the heading of every interval.
    """
    if model != "twist_scale":
        return None
    motion = OdometryIntegrator(model, increments).integrate(np.asarray(omega, float))
    sig = interval_sigmas(motion, noise)
    moved = np.linalg.norm(motion.t, axis=1) > n_sigma * sig[:, 0]
    turned = np.abs(motion.theta) > n_sigma * sig[:, 2]
    return np.column_stack([moved, turned])


def planar_motion_matrix(theta_rad: float, t_xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(4, 4) SE(3) lift of a planar motion: rotation about z by theta, translation (x, y, 0)."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = t_xy_m
    return T


def interval_sigmas(
    motion: PlanarMotion, noise: OdometryNoise, turn_rate_excess_radps: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """(I, 3) default ``[forward_m, lateral_m, yaw_rad]`` sigmas of each interval's planar motion.

    sigma_forward = floor + fraction * |t|; sigma_yaw = floor + fraction * |theta| + per_metre * |t|
    + turn_transient_s * excess; sigma_lateral = lateral_floor + lateral_fraction * |t| + |t| *
    sigma_yaw / 2. ``turn_rate_excess_radps`` (I,): how far the reported turn rate went up and back
    down within each interval (:func:`calibtool.frontend.motion.turn_rate_excess`); None: 0.
    """
    dist = np.linalg.norm(motion.t, axis=1)
    s_t = noise.translation_floor_m + noise.translation_fraction * dist
    s_r = (
        noise.rotation_floor_rad
        + noise.rotation_fraction * np.abs(motion.theta)
        + noise.rotation_per_metre_rad * dist
    )
    if turn_rate_excess_radps is not None:
        s_r = s_r + noise.turn_transient_s * np.asarray(turn_rate_excess_radps, float)
    s_lat = noise.lateral_floor_m + noise.lateral_fraction * dist + 0.5 * dist * s_r
    return np.column_stack([s_t, s_lat, s_r])
