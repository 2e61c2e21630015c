"""Motion programs -> true planar trajectory of ``base_link`` in ``odom``.

A :class:`~calibtool.sim.specs.MotionSpec` is turned into a velocity profile sampled every
``dt_ns`` (trapezoidal profiles for primitives, piecewise-linear for schedules), then integrated
exactly per step (constant v, w over a step = an arc). The motion program is the TRUE motion: a
perfect closed-loop controller follows it, and the wheels turn as the true geometry requires; only
the odometry computed from them is biased. Speeds per step are the mean over the step, so distances
and angles of the primitives are reproduced to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibtool.sim.specs import (
    ArcSpec,
    BackAndForthSpec,
    FigureEightSpec,
    LimitsSpec,
    MotionSpec,
    SpinSpec,
    StraightSpec,
    WaitSpec,
    primitive_of,
)

DT_NS = 1_000_000  # 1 kHz integration grid


@dataclass(frozen=True)
class Trapezoid:
    """A rest-to-rest trapezoidal (or triangular) profile covering ``distance`` > 0."""

    distance: float
    v_peak: float
    accel: float

    @staticmethod
    def plan(distance: float, v_max: float, a_max: float) -> Trapezoid:
        """Fastest profile under |v| <= v_max, |a| <= a_max."""
        v_peak = min(v_max, math.sqrt(distance * a_max))
        return Trapezoid(distance, v_peak, a_max)

    @property
    def t_accel(self) -> float:
        """Duration of the acceleration (and of the deceleration) phase, s."""
        return self.v_peak / self.accel

    @property
    def duration(self) -> float:
        """Total duration, s."""
        d_acc = self.v_peak**2 / self.accel
        return 2 * self.t_accel + (self.distance - d_acc) / self.v_peak

    def position(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Covered distance at times t (s), clamped to [0, distance]."""
        ta, T, a, vp = self.t_accel, self.duration, self.accel, self.v_peak
        t = np.clip(t, 0.0, T)
        s = np.where(
            t < ta,
            0.5 * a * t**2,
            np.where(t < T - ta, 0.5 * a * ta**2 + vp * (t - ta), self.distance - 0.5 * a * (T - t) ** 2),
        )
        return np.minimum(s, self.distance)


@dataclass(frozen=True)
class Segment:
    """A piece of motion on the step grid: per-step mean speeds v (n,) m/s and w (n,) rad/s."""

    kind: str
    v_mps: NDArray[np.float64]
    w_radps: NDArray[np.float64]


def _grid(duration_s: float, dt_s: float) -> NDArray[np.float64]:
    n = max(1, math.ceil(duration_s / dt_s - 1e-9))
    return np.arange(n + 1, dtype=np.float64) * dt_s


def _mean_rate(f: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
    return np.diff(f) / dt_s


def _straight(p: StraightSpec, lim: LimitsSpec, dt: float) -> Segment:
    vmax = min(lim.v_max_mps, p.v_mps or math.inf)
    prof = Trapezoid.plan(abs(p.distance_m), vmax, lim.a_max_mps2)
    s = prof.position(_grid(prof.duration, dt)) * math.copysign(1.0, p.distance_m)
    v = _mean_rate(s, dt)
    return Segment("straight", v, np.zeros_like(v))


def _spin(p: SpinSpec, lim: LimitsSpec, dt: float) -> Segment:
    wmax = min(lim.w_max_radps, p.w_radps or math.inf)
    prof = Trapezoid.plan(abs(p.angle_rad), wmax, lim.alpha_max_radps2)
    th = prof.position(_grid(prof.duration, dt)) * math.copysign(1.0, p.angle_rad)
    w = _mean_rate(th, dt)
    return Segment("spin", np.zeros_like(w), w)


def _curvature_path(
    kappa_knots_s: NDArray[np.float64],
    kappa_knots: NDArray[np.float64],
    length_m: float,
    v_cap: float | None,
    lim: LimitsSpec,
    dt: float,
    kind: str,
) -> Segment:
    """Forward motion along a path of given length whose curvature is piecewise linear in s."""
    k_abs = float(np.max(np.abs(kappa_knots)))
    vmax = min(lim.v_max_mps, v_cap or math.inf, lim.w_max_radps / k_abs if k_abs > 0 else math.inf)
    amax = min(lim.a_max_mps2, lim.alpha_max_radps2 / k_abs if k_abs > 0 else math.inf)
    prof = Trapezoid.plan(length_m, vmax, amax)
    s = prof.position(_grid(prof.duration, dt))
    # heading(s) = integral of the piecewise-linear curvature: exact trapezoid rule on the knots
    dth = np.diff(kappa_knots_s) * 0.5 * (kappa_knots[1:] + kappa_knots[:-1])
    th_knots = np.concatenate([[0.0], np.cumsum(dth)])
    k_at = np.interp(s, kappa_knots_s, kappa_knots)
    idx = np.clip(np.searchsorted(kappa_knots_s, s, side="right") - 1, 0, len(kappa_knots_s) - 2)
    th = th_knots[idx] + (s - kappa_knots_s[idx]) * 0.5 * (kappa_knots[idx] + k_at)
    return Segment(kind, _mean_rate(s, dt), _mean_rate(th, dt))


def _arc(p: ArcSpec, lim: LimitsSpec, dt: float) -> Segment:
    length = p.radius_m * abs(p.angle_rad)
    k = math.copysign(1.0 / p.radius_m, p.angle_rad)
    return _curvature_path(np.array([0.0, length]), np.array([k, k]), length, p.v_mps, lim, dt, "arc")


def _figure_eight(p: FigureEightSpec, lim: LimitsSpec, dt: float) -> Segment:
    R = p.radius_m
    lobe = 2 * math.pi * R
    n_lobes = 2 * p.loops
    k = 1.0 / R
    v = min(lim.v_max_mps, p.v_mps or math.inf, lim.w_max_radps * R)
    # curvature flips over s_tr so that v^2 * dkappa/ds <= alpha_max at cruise speed
    s_tr = min(2 * v * v / (R * lim.alpha_max_radps2), lobe / 2)
    knots_s = [0.0]
    knots_k = [k]
    for i in range(1, n_lobes):
        sign = 1.0 if i % 2 == 0 else -1.0
        sb = i * lobe
        knots_s += [sb - s_tr / 2, sb + s_tr / 2]
        knots_k += [-sign * k, sign * k]
    knots_s.append(n_lobes * lobe)
    knots_k.append(knots_k[-1])
    return _curvature_path(np.array(knots_s), np.array(knots_k), n_lobes * lobe, v, lim, dt, "figure_eight")


def _wait(p: WaitSpec, dt: float) -> Segment:
    n = len(_grid(p.duration_s, dt)) - 1
    return Segment("wait", np.zeros(n), np.zeros(n))


def primitive_segments(motion: MotionSpec, dt_s: float) -> list[Segment]:
    """One segment per executed primitive (back-and-forth expands into its straights)."""
    lim = motion.limits
    out: list[Segment] = []
    for item in motion.primitives or []:
        kind, p = primitive_of(item)
        if isinstance(p, StraightSpec):
            out.append(_straight(p, lim, dt_s))
        elif isinstance(p, SpinSpec):
            out.append(_spin(p, lim, dt_s))
        elif isinstance(p, ArcSpec):
            out.append(_arc(p, lim, dt_s))
        elif isinstance(p, FigureEightSpec):
            out.append(_figure_eight(p, lim, dt_s))
        elif isinstance(p, BackAndForthSpec):
            for _ in range(p.repeats):
                out.append(_straight(StraightSpec(distance_m=p.distance_m, v_mps=p.v_mps), lim, dt_s))
                out.append(_straight(StraightSpec(distance_m=-p.distance_m, v_mps=p.v_mps), lim, dt_s))
        elif isinstance(p, WaitSpec):
            out.append(_wait(p, dt_s))
        else:  # pragma: no cover - the models close the set
            raise AssertionError(kind)
    return out


def schedule_profile(motion: MotionSpec, dt_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-step mean v, w of a piecewise-linear schedule (exact integral of the linear pieces)."""
    rows = np.asarray(motion.schedule, float)
    t_end = rows[-1, 0]
    t = _grid(t_end, dt_s)
    t = np.minimum(t, t_end)
    # cumulative integrals of the piecewise-linear v and w, evaluated at the grid
    cum = []
    for col in (1, 2):
        seg = np.diff(rows[:, 0]) * 0.5 * (rows[1:, col] + rows[:-1, col])
        knots = np.concatenate([[0.0], np.cumsum(seg)])
        idx = np.clip(np.searchsorted(rows[:, 0], t, side="right") - 1, 0, len(rows) - 2)
        val_t = np.interp(t, rows[:, 0], rows[:, col])
        cum.append(knots[idx] + (t - rows[idx, 0]) * 0.5 * (rows[idx, col] + val_t))
    return _mean_rate(cum[0], dt_s), _mean_rate(cum[1], dt_s)


@dataclass(frozen=True)
class Trajectory:
    """True planar trajectory of base_link in odom (starts at the origin, heading 0).

    stamps_ns (M,) int64 from 0 every ``dt_ns``; x_m, y_m (M,) metres; yaw_rad (M,) unwrapped;
    v_mps, w_radps (M - 1,) mean speeds over each step (v along base x, w about z).
    """

    stamps_ns: NDArray[np.int64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    v_mps: NDArray[np.float64]
    w_radps: NDArray[np.float64]

    @property
    def duration_ns(self) -> int:
        """Last stamp, ns."""
        return int(self.stamps_ns[-1])

    def sample(self, t_ns: ArrayLike) -> NDArray[np.float64]:
        """(K, 3) x, y, yaw at times t_ns (K,), linear interpolation (clamped to the span)."""
        t = np.asarray(t_ns, dtype=np.float64).reshape(-1)
        s = self.stamps_ns.astype(np.float64)
        return np.column_stack(
            [np.interp(t, s, self.x_m), np.interp(t, s, self.y_m), np.interp(t, s, self.yaw_rad)]
        )


def integrate(v: NDArray[np.float64], w: NDArray[np.float64], dt_ns: int = DT_NS) -> Trajectory:
    """Exact per-step arc integration of constant (v, w) steps from the origin."""
    dt = dt_ns * 1e-9
    dth = w * dt
    yaw = np.concatenate([[0.0], np.cumsum(dth)])
    mid = yaw[:-1] + dth / 2
    chord = v * dt * np.sinc(dth / (2 * np.pi))  # = 2 v/w sin(w dt / 2)
    x = np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    stamps = np.arange(len(yaw), dtype=np.int64) * dt_ns
    return Trajectory(stamps, x, y, yaw, v, w)


def plan_trajectory(motion: MotionSpec, duration_s: float | None = None, dt_ns: int = DT_NS) -> Trajectory:
    """The true trajectory of a motion program.

    ``duration_s``: total length; a longer one appends standing still, a shorter one cuts the motion
    (the recording stops while moving). None = the program's own length plus 0.5 s at rest.
    """
    dt = dt_ns * 1e-9
    if motion.schedule is not None:
        v, w = schedule_profile(motion, dt)
    else:
        segs = primitive_segments(motion, dt)
        v = np.concatenate([s.v_mps for s in segs])
        w = np.concatenate([s.w_radps for s in segs])
    n_target = len(v) + round(0.5 / dt) if duration_s is None else round(duration_s / dt)
    if n_target > len(v):
        pad = n_target - len(v)
        v = np.concatenate([v, np.zeros(pad)])
        w = np.concatenate([w, np.zeros(pad)])
    else:
        v, w = v[:n_target], w[:n_target]
    return integrate(v, w, dt_ns)


def motion_duration_s(motion: MotionSpec) -> float:
    """Length of one pass of the program, s (without the rest appended by :func:`plan_trajectory`)."""
    dt = DT_NS * 1e-9
    if motion.schedule is not None:
        return float(motion.schedule[-1][0])
    return sum(len(s.v_mps) for s in primitive_segments(motion, dt)) * dt
