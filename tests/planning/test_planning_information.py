"""The numpy information of a predicted chunk is the solver graph's (``information_matrix``), and
the predicted calibration covariance it gives is the one the graph gives, to 1e-6."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from calibtool.config import config_from_dict, load_config
from calibtool.pipeline.solve import solve_logs
from calibtool.planning import predict
from calibtool.planning.belief import load_belief
from calibtool.planning.candidates import rollout
from calibtool.planning.information import plane_tangent_covariances, predicted_information
from calibtool.planning.predict import (
    DrivePath,
    MeasurementModel,
    calibration_covariance_user,
    extend,
    initial_state,
)
from calibtool.planning.settings import PlanningLimits
from calibtool.report import write_run_dir
from calibtool.solver.information import information_matrix
from calibtool.solver.noise import plane_tangent_covariance
from calibtool.solver.settings import PlaneNoise

STRAIGHT = Path(__file__).resolve().parents[2] / "sample_logs" / "jeeves_room_straight"
DRIVES = (
    [{"spin": {"angle_rad": np.pi}}],
    [{"straight": {"distance_m": 1.0}}],
    [{"arc": {"radius_m": 1.0, "angle_rad": np.pi / 2}}],
)


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> MeasurementModel:
    out = tmp_path_factory.mktemp("information") / "run"
    write_run_dir(solve_logs([STRAIGHT], config_from_dict({})), out, html=False)
    return MeasurementModel.of(load_belief(out), load_config(out / "config.yaml"))


def _path(T: np.ndarray, items: list[dict]) -> DrivePath:
    ro = rollout(T[:2, 3], float(np.arctan2(T[1, 0], T[0, 0])), items, PlanningLimits(), 0.05)
    return DrivePath(ro.t_s - ro.t_s[0], ro.xy_m, ro.yaw_rad)


def _chunks(model: MeasurementModel, continuations: bool = True):  # type: ignore[no-untyped-def]
    """(problem, start, integrators, continuation) of first chunks and of continuations."""
    root = initial_state(model)
    for items in DRIVES:
        first = predict._chunk_problem(model, root, _path(root.T_end, items), True)
        yield (*first[:3], False)
        if not continuations:
            continue
        after = extend(model, root, _path(root.T_end, DRIVES[0]))
        cont = predict._chunk_problem(model, after, _path(after.T_end, items), False)
        yield (*cont[:3], True)


def _assert_same(H: np.ndarray, H_ref: np.ndarray) -> None:
    assert H.shape == H_ref.shape
    np.testing.assert_allclose(H, H_ref, rtol=0.0, atol=1e-9 * np.abs(H_ref).max())


def test_chunk_information_is_the_solver_graphs(model: MeasurementModel) -> None:
    n = 0
    for problem, start, integrators, cont in _chunks(model):
        H, lm = predicted_information(problem, start, integrators, continuation=cont)
        H_ref, lm_ref = information_matrix(problem, start, integrators, continuation=cont)
        assert lm == lm_ref and len(lm) > 0
        _assert_same(H, H_ref)
        n += 1
    assert n == 2 * len(DRIVES)


def test_widened_noise_and_no_clock_offsets_too(model: MeasurementModel) -> None:
    """Per-component widenings of every group (``noise_scale``), and a belief without clock offsets
    (no clock-offset tables: the unshifted plane and motion factors)."""
    scale = {"odometry": (1.3, 1.1, 2.0, 1.5, 1.2, 1.0), "plane:re05": (1.5, 2.0, 1.2)}
    scale.update({f"motion:{s.name}": (1.0, 1.4, 1.1, 2.2, 1.0, 1.3) for s in model.belief.sensors})
    scale.update({f"plane:{s.name}": (1.1, 1.7, 1.3) for s in model.belief.sensors if s.name != "re05"})
    for problem, start, integrators, cont in _chunks(model):
        widened = dataclasses.replace(problem, noise_scale=scale)
        H, _ = predicted_information(widened, start, integrators, continuation=cont)
        H_ref, _ = information_matrix(widened, start, integrators, continuation=cont)
        _assert_same(H, H_ref)
        assert not np.allclose(H, predicted_information(problem, start, integrators, continuation=cont)[0])
    no_offsets = dataclasses.replace(model, belief=dataclasses.replace(model.belief, time_offset_s={}))
    for problem, start, integrators, cont in _chunks(no_offsets, continuations=False):  # (the
        # belief's calibration tangent holds the offsets: a continuation's prefix would not fit)
        assert problem.trajectories[0].time_shifts is None
        for p in (problem, dataclasses.replace(problem, noise_scale=scale)):
            H, _ = predicted_information(p, start, integrators, continuation=cont)
            H_ref, _ = information_matrix(p, start, integrators, continuation=cont)
            _assert_same(H, H_ref)


def test_predicted_covariance_is_the_graphs(model: MeasurementModel, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two primitives in a row through ``extend`` (prefix marginalized), numpy vs the gtsam graph."""

    def drive(m: MeasurementModel) -> list[np.ndarray]:
        root = initial_state(m)
        out = []
        for items in DRIVES:
            st = extend(m, root, _path(root.T_end, DRIVES[0]))
            st = extend(m, st, _path(st.T_end, items))
            out.append(calibration_covariance_user(m, st))
        return out

    fast = drive(model)
    monkeypatch.setattr(predict, "predicted_information", information_matrix)
    slow = drive(model)
    for c, c_ref in zip(fast, slow, strict=True):
        np.testing.assert_allclose(c, c_ref, rtol=0.0, atol=1e-6 * np.abs(c_ref).max())
        np.testing.assert_allclose(np.diag(c), np.diag(c_ref), rtol=1e-6)


def test_plane_tangent_covariances_are_the_solvers() -> None:
    rng = np.random.default_rng(5)
    floor = PlaneNoise(floor_normal_rad=0.002, floor_distance_m=0.003)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    coeffs = np.column_stack([n, rng.uniform(-3, 3, 20)])
    A = rng.normal(size=(20, 4, 4)) * 0.01
    cov = A @ np.transpose(A, (0, 2, 1))
    C = plane_tangent_covariances(coeffs, cov, floor)
    for k in range(20):
        np.testing.assert_allclose(
            C[k], plane_tangent_covariance(coeffs[k], cov[k], floor), rtol=1e-12, atol=1e-18
        )
