"""The plane factors of a graph evaluated all at once: cost and whitened linearization.

The errors and Jacobians come from the batched numpy measurement model of ``factors``
(``plane_errors_and_jacobians``, ``shift_poses``, ``sensor_pose_jacobians``), the one the planner's
predicted information uses, so ``solve`` and ``plan-next`` share one implementation of the plane
factor and its derivatives. Noise is applied as GTSAM applies a ``noiseModel.Robust`` around a
Gaussian (``NoiseModelFactor::linearize`` / ``error``): whitening by the base model's square-root
information ``R`` (``r = R e``), then the M-estimator's block reweighting ``sqrt(w(|r|))`` of the
whitened rows (``mEstimator::Base::reweight``), and the cost ``rho(|r|)`` (``Robust::loss``); without
a kernel, ``|r|^2 / 2``. The plane ``CustomFactor``s stay in the graph for everything else
(residual blocks, marginals); :class:`PlaneBlock` stands in for them in the LM loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import gtsam
import numpy as np
from numpy.typing import NDArray

from calibtool.solver import factors
from calibtool.solver.noise import KernelKind, kernel_losses, kernel_weights
from calibtool.solver.problem import TimeShiftTable

_UNIT3 = gtsam.noiseModel.Unit.Create(3)


@dataclass(frozen=True, eq=False)
class PlaneGroup:
    """Plane factors seen by one sensor in one log: one extrinsic, and with a clock offset one
    ``t`` key and the log's time-shift table.

    factor_ids: (n,) indices in the graph. pose_keys / landmark_keys: (n,) keys of ``x`` and ``l``.
    pose_rows: (n,) keyframe index of each factor (its row of ``table``). measured: (n, 4) the
    measured planes as OrientedPlane3 holds them (unit normal, d) in the sensor frame.
    sqrt_information: (n, 3, 3) each factor's whitening ``R`` (base noise model, widened).
    kernel / kernel_width: the M-estimator around it (``'none'``: Gaussian).
    """

    factor_ids: NDArray[np.int64]
    pose_keys: NDArray[np.int64]
    landmark_keys: NDArray[np.int64]
    extrinsic_key: int
    measured: NDArray[np.float64]
    sqrt_information: NDArray[np.float64]
    kernel: KernelKind
    kernel_width: float
    time_offset_key: int | None = None
    table: TimeShiftTable | None = None
    pose_rows: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))

    def __post_init__(self) -> None:
        n = len(self.factor_ids)
        if (self.table is None) != (self.time_offset_key is None):
            raise ValueError("PlaneGroup takes a clock-offset key and a time-shift table together")
        shapes = {
            "pose_keys": (self.pose_keys.shape, (n,)),
            "landmark_keys": (self.landmark_keys.shape, (n,)),
            "measured": (self.measured.shape, (n, 4)),
            "sqrt_information": (self.sqrt_information.shape, (n, 3, 3)),
        }
        if self.table is not None:
            shapes["pose_rows"] = (self.pose_rows.shape, (n,))
        bad = [f"{k} {found} (expected {want})" for k, (found, want) in shapes.items() if found != want]
        if bad:
            raise ValueError(f"PlaneGroup of {n} factors: " + ", ".join(bad))


class PlaneBlock:
    """Cost and linearization of all plane factors of a graph at once (see the module docstring).

    ``pose3_keys``: every Pose3 key of the values the block is evaluated at, in the values' own
    (sorted) order, as ``gtsam.utilities.allPose3s(values).keys()`` lists them: the poses are read
    in one ``extractPose3`` call.
    """

    def __init__(self, groups: Sequence[PlaneGroup], pose3_keys: Sequence[int]) -> None:
        self.groups = tuple(g for g in groups if len(g.factor_ids))
        row = {int(k): r for r, k in enumerate(pose3_keys)}
        self._n_pose3 = len(row)
        self._pose_rows = [np.array([row[int(k)] for k in g.pose_keys], np.intp) for g in self.groups]
        self._extrinsic_rows = [row[g.extrinsic_key] for g in self.groups]
        keys = np.concatenate([g.landmark_keys for g in self.groups]) if self.groups else np.zeros(0)
        self._landmark_keys, inverse = np.unique(keys.astype(np.int64), return_inverse=True)
        splits = np.cumsum([len(g.factor_ids) for g in self.groups])[:-1]
        self._landmark_rows = np.split(inverse.reshape(-1), splits)
        ids = np.concatenate([g.factor_ids for g in self.groups]) if self.groups else np.zeros(0, np.int64)
        self._order = np.argsort(ids, kind="stable")  # the graph's order, for the linear factors
        self.factor_ids: NDArray[np.int64] = ids[self._order].astype(np.int64)

    def __len__(self) -> int:
        return len(self.factor_ids)

    def whitened_errors(self, values: gtsam.Values) -> list[NDArray[np.float64]]:
        """Per group, the whitened errors ``R e`` (n, 3) at ``values``."""
        if not self.groups:
            return []
        poses, landmarks = self._read(values)
        out = []
        for gi, g in enumerate(self.groups):
            S = self._sensor_poses(gi, poses, values)[0]
            e = factors.plane_errors(g.measured, landmarks[self._landmark_rows[gi]], S)
            out.append(np.einsum("kab,kb->ka", g.sqrt_information, e))
        return out

    def error(self, values: gtsam.Values) -> float:
        """The factors' summed cost at ``values``, as ``NoiseModelFactor::error`` has each."""
        total = 0.0
        for g, r in zip(self.groups, self.whitened_errors(values), strict=True):
            total += float(np.sum(kernel_losses(g.kernel, g.kernel_width, np.linalg.norm(r, axis=1))))
        return total

    def linearize(self, values: gtsam.Values) -> list[gtsam.GaussianFactor]:
        """One whitened ``JacobianFactor`` per plane factor, in the graph's order: ``A`` blocks on
        (x, phi, l[, t]) and ``b = -r``, both reweighted by ``sqrt(w(|r|))``, as
        ``NoiseModelFactor::linearize`` builds them (unit noise)."""
        if not self.groups:
            return []
        poses, landmarks = self._read(values)
        out: list[gtsam.GaussianFactor] = []
        for gi, g in enumerate(self.groups):
            S, J_x, J_tau = self._sensor_poses(gi, poses, values, with_jacobians=True)
            e, J_T, J_l = factors.plane_errors_and_jacobians(
                g.measured, landmarks[self._landmark_rows[gi]], S
            )
            W = g.sqrt_information
            r = np.einsum("kab,kb->ka", W, e)
            s = np.sqrt(kernel_weights(g.kernel, g.kernel_width, np.linalg.norm(r, axis=1)))
            blocks = [W @ (J_T @ J_x), W @ J_T, W @ J_l]
            if J_tau is not None:
                blocks.append(W @ (J_T @ J_tau[:, :, None]))
            Ab = np.concatenate([*blocks, -r[:, :, None]], axis=2) * s[:, None, None]
            out += self._factors(g, Ab)
        return [out[k] for k in self._order]

    def _factors(self, g: PlaneGroup, Ab: NDArray[np.float64]) -> list[gtsam.GaussianFactor]:
        """JacobianFactors from the augmented rows ``[A_x A_phi A_l (A_t) | b]`` (n, 3, 16 or 17).
        The Python wrapper takes at most three keys per JacobianFactor: the four-key ones are made
        from a ``VerticalBlockMatrix`` through ``GaussianConditional``'s constructor and copied into
        a plain JacobianFactor."""
        e = g.extrinsic_key
        if g.time_offset_key is None:
            return [
                gtsam.JacobianFactor(int(x), a[:, :6], e, a[:, 6:12], int(lm), a[:, 12:15], a[:, 15], _UNIT3)
                for x, lm, a in zip(g.pose_keys, g.landmark_keys, Ab, strict=True)
            ]
        t = g.time_offset_key
        return [
            gtsam.JacobianFactor(
                gtsam.GaussianConditional(
                    [int(x), e, int(lm), t], 1, gtsam.VerticalBlockMatrix([6, 6, 3, 1, 1], a)
                )
            )
            for x, lm, a in zip(g.pose_keys, g.landmark_keys, Ab, strict=True)
        ]

    def _read(self, values: gtsam.Values) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """All Pose3 values (P, 4, 4) and the block's landmarks (U, 4) at ``values``."""
        flat = np.asarray(gtsam.utilities.extractPose3(values), float)
        if len(flat) != self._n_pose3:
            raise ValueError(
                f"PlaneBlock was built for values with {self._n_pose3} Pose3 entries; these have "
                f"{len(flat)}; evaluate it at values of the graph it was built with (same keys)"
            )
        poses = np.zeros((len(flat), 4, 4))
        poses[:, :3, :3] = flat[:, :9].reshape(-1, 3, 3)
        poses[:, :3, 3] = flat[:, 9:]
        poses[:, 3, 3] = 1.0
        landmarks = np.array(
            [values.atOrientedPlane3(int(k)).planeCoefficients() for k in self._landmark_keys], float
        ).reshape(-1, 4)
        return poses, landmarks

    def _sensor_poses(
        self, gi: int, poses: NDArray[np.float64], values: gtsam.Values, with_jacobians: bool = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        """Sensor poses ``S = x Delta_i(tau) phi`` (n, 4, 4) of group ``gi`` (``Delta = I`` without
        a clock offset) and, ``with_jacobians``, dS/dx (n, 6, 6) and dS/dtau (n, 6) or None."""
        g = self.groups[gi]
        x, phi = poses[self._pose_rows[gi]], poses[self._extrinsic_rows[gi]]
        n = len(x)
        if g.table is None or g.time_offset_key is None:
            S = x @ phi
            if not with_jacobians:
                return S, np.zeros((0, 6, 6)), None
            J_x = factors.sensor_pose_jacobians(phi, np.eye(4)[None], np.zeros((1, 6)))[0]
            return S, np.broadcast_to(J_x, (n, 6, 6)), None
        tau = float(values.atVector(g.time_offset_key)[0])
        D, xi = factors.shift_poses(g.table, g.pose_rows, tau)
        S = x @ (D @ phi)
        if not with_jacobians:
            return S, np.zeros((0, 6, 6)), None
        J_x, J_tau = factors.sensor_pose_jacobians(phi, D, xi)
        return S, J_x, J_tau


class PlaneBlockBuilder:
    """Collects plane factors as a graph gets them, grouped by (extrinsic, clock offset, table)."""

    def __init__(self, kernel: KernelKind, kernel_width: float) -> None:
        self.kernel, self.kernel_width = kernel, float(kernel_width)
        self._rows: dict[tuple[int, int | None, int], dict[str, Any]] = {}

    def add(
        self,
        factor_id: int,
        pose_key: int,
        extrinsic_key: int,
        landmark_key: int,
        coeffs: NDArray[np.float64],
        whitening: gtsam.noiseModel.Base,
        time_offset_key: int | None = None,
        table: TimeShiftTable | None = None,
        pose_row: int = 0,
    ) -> None:
        """One factor: measured sensor-frame ``coeffs`` (4,), ``whitening`` the Gaussian (or
        diagonal) model inside the robust kernel; with a clock offset, its key, the log's
        time-shift table and the factor's keyframe index there."""
        group = self._rows.setdefault(
            (extrinsic_key, time_offset_key, id(table)),
            {"table": table, "fid": [], "x": [], "l": [], "i": [], "m": [], "R": []},
        )
        group["fid"].append(factor_id)
        group["x"].append(pose_key)
        group["l"].append(landmark_key)
        group["i"].append(pose_row)
        group["m"].append(gtsam.OrientedPlane3(np.asarray(coeffs, float)).planeCoefficients())
        group["R"].append(np.asarray(cast(gtsam.noiseModel.Gaussian, whitening).R(), float))

    def build(self, pose3_keys: Sequence[int]) -> PlaneBlock:
        """The block over values whose Pose3 keys are ``pose3_keys`` (see :class:`PlaneBlock`)."""
        groups = [
            PlaneGroup(
                factor_ids=np.array(g["fid"], np.int64),
                pose_keys=np.array(g["x"], np.int64),
                landmark_keys=np.array(g["l"], np.int64),
                extrinsic_key=ke,
                measured=np.array(g["m"], float).reshape(-1, 4),
                sqrt_information=np.array(g["R"], float).reshape(-1, 3, 3),
                kernel=self.kernel,
                kernel_width=self.kernel_width,
                time_offset_key=kt,
                table=g["table"],
                pose_rows=np.array(g["i"], np.intp),
            )
            for (ke, kt, _), g in self._rows.items()
        ]
        return PlaneBlock(groups, pose3_keys)
