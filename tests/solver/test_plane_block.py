"""The batched plane block is the plane factors: errors, costs and whitened linear factors equal
GTSAM's own (``errorVector``, ``NoiseModelFactor::linearize`` / ``error`` with robust and full
Gaussian noise), and LM with it is LM over the whole graph."""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import gtsam
import numpy as np
import pytest

from calibtool.solver import factors as fac
from calibtool.solver import solve as solve_module
from calibtool.solver.graph import StartValues, build_graph, without_factors
from calibtool.solver.lm import levenberg_marquardt, linearize, total_error
from calibtool.solver.noise import KernelKind, kernel_losses, kernel_weights, kernel_width, robust, widened
from calibtool.solver.odometry import OdometryIntegrator
from calibtool.solver.plane_block import PlaneBlockBuilder, PlaneGroup
from calibtool.solver.settings import OptimizerSettings, RobustKernel, SolverConfig

from . import scenes
from .test_factors import _random_plane, _random_pose, _shift_table

KERNELS: tuple[KernelKind, ...] = ("none", "huber", "cauchy")


def test_plane_errors_are_gtsams_error_vector() -> None:
    rng = np.random.default_rng(1)
    K = 50
    measured = rng.normal(size=(K, 4)) * [1.0, 1.0, 1.0, 2.0]  # normals of any length
    landmarks = rng.normal(size=(K, 4)) * [3.0, 3.0, 3.0, 2.0]
    poses = [_random_pose(rng) for _ in range(K)]
    err = fac.plane_errors(measured, landmarks, np.array([p.matrix() for p in poses]))
    for k in range(K):
        m, lm = gtsam.OrientedPlane3(measured[k]), gtsam.OrientedPlane3(landmarks[k])
        want = m.errorVector(lm.transform(poses[k]))
        np.testing.assert_allclose(err[k], want, rtol=0.0, atol=1e-12 * max(1.0, np.abs(want).max()))


def test_kernel_weights_and_losses_are_gtsams() -> None:
    r = np.concatenate([np.linspace(0.0, 10.0, 41), [1e-9, 2.8, 1e3]])
    for kind, make in (
        ("huber", gtsam.noiseModel.mEstimator.Huber),
        ("cauchy", gtsam.noiseModel.mEstimator.Cauchy),
    ):
        for k in (0.5, 2.8, 3.55):
            m = make.Create(k)
            np.testing.assert_allclose(kernel_weights(kind, k, r), [m.weight(x) for x in r], rtol=1e-13)
            np.testing.assert_allclose(kernel_losses(kind, k, r), [m.loss(x) for x in r], rtol=1e-13)
    np.testing.assert_array_equal(kernel_weights("none", 1.0, r), np.ones_like(r))
    np.testing.assert_allclose(kernel_losses("none", 1.0, r), 0.5 * r * r, rtol=1e-15)


def _random_covariance(rng: np.random.Generator) -> np.ndarray:
    """A full (3, 3) plane covariance (correlated normal and distance), sigmas of mrad and mm."""
    A = rng.normal(size=(3, 3)) * np.array([2e-3, 2e-3, 3e-3])[:, None]
    return A @ A.T + np.diag([1e-7, 1e-7, 1e-6])


def _scene(rng: np.random.Generator, kernel: KernelKind, sigma_scale: float):  # type: ignore[no-untyped-def]
    """Values and two groups of plane factors (plain on E(0), clock-offset on E(1) with a table),
    interleaved in one graph, with full Gaussian noise (one group widened) in ``kernel``."""
    n_poses, n_lm = 5, 4
    values = gtsam.Values()
    xs = [int(gtsam.symbol("x", i)) for i in range(n_poses)]
    ls = [int(gtsam.symbol("l", j)) for j in range(n_lm)]
    es, kt = [int(gtsam.symbol("e", s)) for s in range(2)], int(gtsam.symbol("t", 1))
    for k in xs:
        values.insert(k, _random_pose(rng))
    for k in es:
        values.insert(k, _random_pose(rng, 0.3))
    for k in ls:
        values.insert(k, _random_plane(rng))
    values.insert(kt, np.array([float(rng.uniform(-0.1, 0.1))]))
    table = _shift_table(rng, n_poses)
    width = kernel_width(RobustKernel(kind=kernel), 3)
    builder = PlaneBlockBuilder(kernel, width)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(es[0], gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    for f in range(16):
        i, j, shifted = int(rng.integers(n_poses)), int(rng.integers(n_lm)), bool(f % 2)
        coeffs = _random_plane(rng).planeCoefficients()
        base = gtsam.noiseModel.Gaussian.Covariance(sigma_scale**2 * _random_covariance(rng))
        whitening = widened(base, [1.5, 1.2, 2.0]) if shifted else base
        noise = robust(whitening, RobustKernel(kind=kernel))
        e = es[1] if shifted else es[0]
        if shifted:
            factor = fac.shifted_plane_factor(xs[i], e, ls[j], kt, coeffs, table, i, noise)
        else:
            factor = fac.plane_factor(xs[i], e, ls[j], coeffs, noise)
        fid = graph.size()
        graph.add(factor)
        builder.add(
            fid, xs[i], e, ls[j], coeffs, whitening, kt if shifted else None, table if shifted else None, i
        )
    block = builder.build(list(gtsam.utilities.allPose3s(values).keys()))
    return graph, values, block


def _dense(f: gtsam.GaussianFactor) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per key, the whitened A block of a linear factor, with its b."""
    jf = gtsam.JacobianFactor(f)
    A, b = jf.jacobian()
    out, col = {}, 0
    for key in jf.keys():
        d = 1 if gtsam.Symbol(key).chr() == ord("t") else (3 if gtsam.Symbol(key).chr() == ord("l") else 6)
        out[int(key)] = (A[:, col : col + d], b)
        col += d
    return out


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("sigma_scale", [1.0, 30.0])  # random planes: whitened errors far out / near
def test_block_linearization_and_cost_are_each_factors(kernel: KernelKind, sigma_scale: float) -> None:
    rng = np.random.default_rng(7)
    graph, values, block = _scene(rng, kernel, sigma_scale)
    ids = list(block.factor_ids)
    assert ids == list(range(1, graph.size()))  # every plane factor, in the graph's order
    for fid, mine in zip(ids, block.linearize(values), strict=True):
        f = graph.at(fid)
        theirs, got = _dense(f.linearize(values)), _dense(mine)
        assert list(got) == list(theirs) == list(f.keys())
        for key, (A, b) in theirs.items():
            scale = max(1.0, float(np.abs(A).max()), float(np.abs(b).max()))
            np.testing.assert_allclose(got[key][0], A, rtol=0.0, atol=1e-9 * scale)
            np.testing.assert_allclose(got[key][1], b, rtol=0.0, atol=1e-9 * scale)
    plane_cost = sum(graph.at(i).error(values) for i in ids)
    assert block.error(values) == pytest.approx(plane_cost, rel=1e-12)
    assert total_error(without_factors(graph, block.factor_ids), [block], values) == pytest.approx(
        graph.error(values), rel=1e-12
    )
    r = np.linalg.norm(np.concatenate(block.whitened_errors(values)), axis=1)
    width = kernel_width(RobustKernel(), 3)
    assert r.max() > 3 * width and (sigma_scale == 1.0 or r.min() < width)  # both sides of the kernel


def test_block_refuses_values_with_other_poses() -> None:
    _, values, block = _scene(np.random.default_rng(2), "cauchy", 1.0)
    values.insert(int(gtsam.symbol("x", 99)), gtsam.Pose3())
    with pytest.raises(ValueError, match="built for values with 7 Pose3 entries; these have 8"):
        block.error(values)


def test_a_block_without_planes_costs_nothing() -> None:
    _, values, _ = _scene(np.random.default_rng(2), "cauchy", 1.0)
    empty = PlaneBlockBuilder("cauchy", 2.8).build([])  # built for no values at all
    assert empty.error(values) == 0.0 and empty.linearize(values) == [] and len(empty) == 0


def test_plane_group_checks_its_shapes() -> None:
    n = np.zeros(2, np.int64)
    with pytest.raises(ValueError, match=r"measured \(2, 3\) \(expected \(2, 4\)\)"):
        PlaneGroup(n, n, n, 0, np.zeros((2, 3)), np.zeros((2, 3, 3)), "none", 1.0)
    with pytest.raises(ValueError, match="clock-offset key and a time-shift table together"):
        PlaneGroup(n, n, n, 0, np.zeros((2, 4)), np.zeros((2, 3, 3)), "none", 1.0, time_offset_key=5)


def _problem(with_offsets: bool, kernel: KernelKind = "cauchy"):  # type: ignore[no-untyped-def]
    settings = SolverConfig(robust=RobustKernel(kind=kernel))
    problem, _ = scenes.make_problem({"spin": [(0.3, 0.8, 6.0), (0.0, -0.8, 6.0)]}, seed=3, settings=settings)
    if with_offsets:
        rng = np.random.default_rng(5)
        trajectories = tuple(
            replace(t, time_shifts=_shift_table(rng, t.n_poses)) for t in problem.trajectories
        )
        problem = replace(problem, trajectories=trajectories)
    return problem


def _graph(problem):  # type: ignore[no-untyped-def]
    odo = problem.odometry
    integrators = {
        t.name: OdometryIntegrator(odo.model, t.increments, None, odo.track_width_m)
        for t in problem.trajectories
    }
    return build_graph(problem, StartValues.from_problem(problem), integrators)


def _pose_values(values: gtsam.Values) -> np.ndarray:
    return np.asarray(gtsam.utilities.extractPose3(values), float)


@pytest.mark.parametrize(("with_offsets", "kernel"), [(False, "cauchy"), (True, "cauchy"), (True, "huber")])
def test_lm_with_the_block_is_lm_over_the_whole_graph(with_offsets: bool, kernel: KernelKind) -> None:
    problem = _problem(with_offsets, kernel)
    graph, values, index = _graph(problem)
    assert len(index.planes) == sum(len(v) for g, v in index.groups.items() if g.startswith("plane:")) > 50
    assert (index.planes.groups[0].table is not None) == with_offsets
    key_dims = index.key_dims(len(problem.odometry.param_names))
    opt = OptimizerSettings()
    old = levenberg_marquardt(graph, values, key_dims, opt)
    rest = without_factors(graph, index.planes.factor_ids)
    assert rest.size() == graph.size() - len(index.planes)
    new = levenberg_marquardt(rest, values, key_dims, opt, batched=[index.planes])
    assert new.converged and old.converged and new.iterations == old.iterations > 2
    np.testing.assert_allclose(_pose_values(new.values), _pose_values(old.values), rtol=0.0, atol=1e-9)
    for key in index.landmark_keys.values():
        np.testing.assert_allclose(
            new.values.atOrientedPlane3(key).planeCoefficients(),
            old.values.atOrientedPlane3(key).planeCoefficients(),
            rtol=0.0,
            atol=1e-9,
        )
    assert total_error(rest, [index.planes], new.values) == pytest.approx(graph.error(old.values), rel=1e-9)
    # one linear system: the whole graph's, factor by factor
    mine, theirs = linearize(rest, [index.planes], values), graph.linearize(values)
    assert mine.size() == theirs.size()
    np.testing.assert_allclose(mine.hessian()[0], theirs.hessian()[0], rtol=1e-9, atol=1e-9)


def _raising(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
    raise AssertionError("a plane factor's callback was called in the LM loop")


def test_optimize_leaves_the_plane_callbacks_out() -> None:
    problem = _problem(True)
    graph, values, index = _graph(problem)
    outcome, trace = solve_module._optimize(graph, values, problem, index)
    plane_ids = set(index.planes.factor_ids.tolist())
    stand_in = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        stand_in.add(gtsam.CustomFactor(f.noiseModel(), f.keys(), partial(_raising)) if i in plane_ids else f)
    again, trace_again = solve_module._optimize(stand_in, values, problem, index)
    assert again.iterations == outcome.iterations
    assert [s.cost for s in trace_again] == [s.cost for s in trace]
    np.testing.assert_array_equal(_pose_values(again.values), _pose_values(outcome.values))
