"""True and nominal ("hand-measured") sensor extrinsics of a simulated robot.

``T_base_frame`` maps points of the cloud frame (``frame_id``) into ``base_link``. For optical
sensors the cloud frame is the optical frame (z forward, x right, y down) and
``T_base_frame = T_base_body @ T_BODY_OPTICAL``; the nominal extrinsic is the true one perturbed
by a fixed-size translation and rotation in random directions drawn from the seed (or given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibtool.geometry import T_from_xyz_rpy
from calibtool.sim.specs import Laser2dSpec, LidarSpec, MountSpec, NominalErrorSpec, RgbdSpec

#: optical frame in the sensor body frame: x_opt = -y_body, y_opt = -z_body, z_opt = x_body
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_BODY_OPTICAL = np.eye(4)
T_BODY_OPTICAL[:3, :3] = R_BODY_OPTICAL


@dataclass(frozen=True)
class SensorExtrinsics:
    """One sensor's cloud-frame pose in base_link: truth (4, 4) and the nominal /tf_static guess (4, 4)."""

    name: str
    frame_id: str
    T_base_frame_true: NDArray[np.float64]
    T_base_frame_nominal: NDArray[np.float64]


def _mount_T(m: MountSpec) -> NDArray[np.float64]:
    return T_from_xyz_rpy(m.translation_m, m.rotation_rpy_rad)


def _random_unit(rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def perturb(T: NDArray[np.float64], err: NominalErrorSpec, rng: np.random.Generator) -> NDArray[np.float64]:
    """T with its translation moved by ``err.translation_m`` and its rotation turned by
    ``err.rotation_deg`` about a random base-frame axis (``R_nom = R_err @ R_true``)."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + err.translation_m * _random_unit(rng)
    R_err = Rotation.from_rotvec(math.radians(err.rotation_deg) * _random_unit(rng)).as_matrix()
    out[:3, :3] = R_err @ T[:3, :3]
    return out


def sensor_extrinsics(
    name: str,
    spec: LidarSpec | RgbdSpec | Laser2dSpec,
    default_error: NominalErrorSpec,
    rng: np.random.Generator,
) -> SensorExtrinsics:
    """True and nominal cloud-frame extrinsics of one sensor (the rng is only used for the error draw)."""
    optical = isinstance(spec, RgbdSpec) and spec.optical
    T_true = _mount_T(spec.mount)
    if spec.nominal is not None:
        T_nom = _mount_T(spec.nominal)
    else:
        T_nom = perturb(T_true, spec.nominal_error or default_error, rng)
    if optical:
        T_true = T_true @ T_BODY_OPTICAL
        T_nom = T_nom @ T_BODY_OPTICAL
    return SensorExtrinsics(name, spec.frame_id, T_true, T_nom)
