"""Wheel encoders and the biased wheel odometry computed from them.

True wheel geometry = nominal * (1 + bias). The wheels turn as the TRUE kinematics require for the
true motion (``dphi_L = (v - w b/2) / r_L``, ``dphi_R = (v + w b/2) / r_R``). Encoders sample the
wheel angles at ``rate_hz`` with a multiplicative noise on each increment (slip-like, accumulates)
and quantization to ``ticks_per_rev``. The odometry integrates the quantized angles with the NOMINAL
geometry (model ``diff_drive`` of docs/formats.md): ``ds = r (dphi_L + dphi_R) / 2``,
``dtheta = r (dphi_R - dphi_L) / b``. During a wheel-slip burst a wheel's encoder increments are
multiplied by ``1 + frac`` (the wheel spins on the floor) while the true motion is unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import SimulationError
from calibtool.sim.motion import Trajectory, integrate
from calibtool.sim.specs import DriveSpec, SlipBurstSpec, SlipSpec


@dataclass(frozen=True)
class WheelGeometry:
    """Differential-drive geometry: wheel radii and track width, metres."""

    left_radius_m: float
    right_radius_m: float
    track_width_m: float

    @staticmethod
    def nominal(drive: DriveSpec) -> WheelGeometry:
        """What the odometry assumes."""
        return WheelGeometry(drive.wheel_radius_m, drive.wheel_radius_m, drive.track_width_m)

    @staticmethod
    def true(drive: DriveSpec) -> WheelGeometry:
        """The physical robot: nominal * (1 + bias)."""
        b = drive.bias
        return WheelGeometry(
            drive.wheel_radius_m * (1 + b.left_radius_frac),
            drive.wheel_radius_m * (1 + b.right_radius_frac),
            drive.track_width_m * (1 + b.track_frac),
        )


def twist_scale_equivalent(true: WheelGeometry, nominal: WheelGeometry) -> tuple[float, float, float]:
    """(linear_scale, angular_scale, curvature_radpm) of docs/formats.md for a true geometry.

    From the nominal odometry's v and w: true w = angular_scale * w + curvature * v with
    angular_scale = mean(r) / r_nom * track_nom / track and curvature = (r_R - r_L) / (r_nom * track);
    true v = linear_scale * v plus w * track_nom * (r_R - r_L) / (4 r_nom), which the solver's
    model writes as curvature * track_nom**2 / 4 * w (equal up to track / track_nom).
    """
    r_mean = 0.5 * (true.left_radius_m + true.right_radius_m)
    r_nom = 0.5 * (nominal.left_radius_m + nominal.right_radius_m)
    lin = r_mean / r_nom
    curvature = (true.right_radius_m - true.left_radius_m) / (r_nom * true.track_width_m)
    return lin, lin * nominal.track_width_m / true.track_width_m, curvature


@dataclass(frozen=True)
class OdometryStream:
    """Encoder readings and wheel odometry at the drive rate.

    stamps_ns (N,) from 0; wheel_angle_rad (N, 2) measured [left, right] angles (quantized);
    wheel_rate_radps (N, 2); pose x_m, y_m, yaw_rad (N,) of base_link in odom from the nominal
    model; v_mps, w_radps (N,) twist in base_link (backward difference, 0 at the first sample).
    """

    stamps_ns: NDArray[np.int64]
    wheel_angle_rad: NDArray[np.float64]
    wheel_rate_radps: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    v_mps: NDArray[np.float64]
    w_radps: NDArray[np.float64]


def true_wheel_angles(traj: Trajectory, geom: WheelGeometry) -> NDArray[np.float64]:
    """(M, 2) true [left, right] wheel angles, rad, at the trajectory's stamps (from 0)."""
    dt = np.diff(traj.stamps_ns) * 1e-9
    half_b = 0.5 * geom.track_width_m
    d_left = (traj.v_mps - traj.w_radps * half_b) * dt / geom.left_radius_m
    d_right = (traj.v_mps + traj.w_radps * half_b) * dt / geom.right_radius_m
    return np.column_stack(
        [np.concatenate([[0.0], np.cumsum(d_left)]), np.concatenate([[0.0], np.cumsum(d_right)])]
    )


def integrate_diff_drive(
    wheel_angle_rad: NDArray[np.float64], stamps_ns: NDArray[np.int64], geom: WheelGeometry
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]:
    """Dead reckoning from wheel angles (N, 2): x, y, yaw (N,) and v, w (N,) with geometry ``geom``."""
    d = np.diff(wheel_angle_rad, axis=0)
    ds = 0.5 * (geom.left_radius_m * d[:, 0] + geom.right_radius_m * d[:, 1])
    dth = (geom.right_radius_m * d[:, 1] - geom.left_radius_m * d[:, 0]) / geom.track_width_m
    dt_s = np.diff(stamps_ns) * 1e-9
    v = ds / dt_s
    w = dth / dt_s
    # integrate() takes speeds on a uniform grid; the drive grid is uniform by construction
    step_ns = int(stamps_ns[1] - stamps_ns[0]) if len(stamps_ns) > 1 else 1
    tr = integrate(v, w, step_ns)
    return tr.x_m, tr.y_m, tr.yaw_rad, np.concatenate([[0.0], v]), np.concatenate([[0.0], w])


def generate_slip_bursts(slip: SlipSpec, duration_ns: int, rng: np.random.Generator) -> list[SlipBurstSpec]:
    """``slip.count`` bursts, one starting uniformly inside each of ``count`` equal slots of the recording.

    Raises SimulationError when a burst does not fit in its slot.
    """
    slot_s = duration_ns * 1e-9 / slip.count
    if slip.duration_s >= slot_s:
        raise SimulationError(
            f"slip: {slip.count} bursts of duration_s {slip.duration_s} do not fit in a"
            f" {duration_ns * 1e-9:.2f} s recording (one per {slot_s:.2f} s slot);"
            " shorten duration_s or lower count"
        )
    out = []
    for i in range(slip.count):
        start = i * slot_s + rng.uniform(0.0, slot_s - slip.duration_s)
        left, right = rng.uniform(0.0, slip.max_frac, size=2)
        out.append(
            SlipBurstSpec(
                start_s=float(start),
                duration_s=slip.duration_s,
                left_frac=float(left),
                right_frac=float(right),
            )
        )
    return out


def slip_factors(stamps_ns: NDArray[np.int64], bursts: Sequence[SlipBurstSpec]) -> NDArray[np.float64]:
    """(N - 1, 2) factors on the [left, right] increments between samples stamps_ns (N,) ns.

    An increment overlapping a burst by a fraction f of its interval is multiplied by ``1 + f * frac``
    (so the angle gained inside the burst is exactly ``1 + frac`` times the true one).
    """
    t0 = stamps_ns[:-1].astype(np.float64) * 1e-9
    t1 = stamps_ns[1:].astype(np.float64) * 1e-9
    f = np.ones((len(t0), 2))
    for b in bursts:
        overlap = np.clip(np.minimum(t1, b.start_s + b.duration_s) - np.maximum(t0, b.start_s), 0.0, None)
        share = overlap / np.maximum(t1 - t0, 1e-12)
        f[:, 0] += share * b.left_frac
        f[:, 1] += share * b.right_frac
    return f


def simulate_odometry(
    traj: Trajectory,
    drive: DriveSpec,
    rng: np.random.Generator,
    slip_bursts: Sequence[SlipBurstSpec] = (),
) -> OdometryStream:
    """Encoders + nominal-model odometry at ``drive.rate_hz`` over the trajectory's span.

    ``slip_bursts``: the bursts to apply (``drive.slip_bursts`` plus generated ones; the caller
    resolves them, see :func:`generate_slip_bursts`).
    """
    period_ns = round(1e9 / drive.rate_hz)
    stamps = np.arange(0, traj.duration_ns + 1, period_ns, dtype=np.int64)
    phi_true = true_wheel_angles(traj, WheelGeometry.true(drive))
    s = traj.stamps_ns.astype(np.float64)
    phi = np.column_stack([np.interp(stamps.astype(np.float64), s, phi_true[:, k]) for k in range(2)])
    d_turned = np.diff(phi, axis=0)  # what the encoders see turn: the true increments, slipping or not
    if slip_bursts:
        d_turned = d_turned * slip_factors(stamps, slip_bursts)
    sigma = drive.encoder.increment_noise_frac
    d_meas = d_turned * (1.0 + sigma * rng.standard_normal(d_turned.shape)) if sigma > 0 else d_turned
    phi_cont = np.vstack([np.zeros((1, 2)), np.cumsum(d_meas, axis=0)])
    q = 2 * math.pi / drive.encoder.ticks_per_rev
    phi_q = np.floor(phi_cont / q + 1e-9) * q
    rate = np.vstack([np.zeros((1, 2)), np.diff(phi_q, axis=0) / (period_ns * 1e-9)])
    x, y, yaw, v, w = integrate_diff_drive(phi_q, stamps, WheelGeometry.nominal(drive))
    return OdometryStream(stamps, phi_q, rate, x, y, yaw, v, w)
