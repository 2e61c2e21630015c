"""Batch SCLAM: ``solve`` (one Levenberg-Marquardt optimization) and ``solve_em`` (EM refinement).

``solve`` validates the problem (malformed input raises :class:`SolverError`), builds the graph,
optimizes, takes the joint marginal of the calibration keys and judges observability from the
data alone. A degenerate or failing problem never raises: it comes back with ``status``
'degenerate' (some parameter decided by its prior) or 'failed' (no convergence, numerical failure).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import gtsam
import numpy as np

from calibtool.errors import one_line
from calibtool.geometry import vec6_from_T
from calibtool.solver import assemble
from calibtool.solver.calibration import (
    calib_params,
    calib_vector,
    calibration_information,
    normalized_change,
)
from calibtool.solver.graph import GraphIndex, StartValues, build_graph, orient_landmarks
from calibtool.solver.lm import LMOutcome, levenberg_marquardt
from calibtool.solver.observability import CalibParam, ObservabilityResult, analyse_observability
from calibtool.solver.odometry import OdometryIntegrator, excitation
from calibtool.solver.problem import Association, CalibProblem, PlaneMeasurement
from calibtool.solver.results import ConvergenceStep, SolveOutput, Status
from calibtool.solver.settings import EMSettings
from calibtool.solver.validate import validate_problem

_NUMERICAL_ERRORS = (RuntimeError, ValueError, np.linalg.LinAlgError)


def solve(problem: CalibProblem) -> SolveOutput:
    """Optimize the whole problem from its initial values; see the module docstring."""
    validate_problem(problem)
    return _solve_from(problem, StartValues.from_problem(problem))


def _optimize(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, problem: CalibProblem, index: GraphIndex
) -> tuple[LMOutcome, list[ConvergenceStep]]:
    """Levenberg-Marquardt, recording cost and calibration change per accepted step."""
    params = calib_params(problem)
    trace = [ConvergenceStep(0, graph.error(values), 0.0)]
    last = [calib_vector(values, problem, index)]

    tol = problem.settings.optimizer.calibration_change_tol

    def record(it: int, cost: float, vals: gtsam.Values) -> bool:
        calib = calib_vector(vals, problem, index)
        change = normalized_change(last[0], calib, params)
        decrease = trace[-1].cost - cost
        trace.append(ConvergenceStep(it, cost, change))
        last[0] = calib
        return it >= 2 and change < tol and decrease <= 1e-4 * cost

    key_dims = index.key_dims(len(problem.odometry.param_names))
    outcome = levenberg_marquardt(graph, values, key_dims, problem.settings.optimizer, record)
    return outcome, trace


def _solve_from(problem: CalibProblem, start: StartValues) -> SolveOutput:
    """Build, optimize and analyse, starting at ``start`` (priors stay those of the problem)."""
    t0 = time.perf_counter()
    start = replace(start, landmarks=orient_landmarks(problem, start))
    odo, noise = problem.odometry, problem.settings.odometry_noise
    integrators = {
        t.name: OdometryIntegrator(
            odo.model,
            t.increments,
            excitation(odo.model, t.increments, odo.initial_vector(), noise),
            odo.track_width_m,
        )
        for t in problem.trajectories
    }
    graph, values, index = build_graph(problem, start, integrators)
    t1 = time.perf_counter()
    try:
        outcome, trace = _optimize(graph, values, problem, index)
    except _NUMERICAL_ERRORS as err:
        return _output(problem, graph, values, index, [], "failed", one_line(f"optimization failed: {err}"))
    t2 = time.perf_counter()
    status: Status = "ok" if outcome.converged else "failed"
    message = "" if outcome.converged else outcome.message
    out = _output(problem, graph, outcome.values, index, trace, status, message)
    timing = {"time_build_s": t1 - t0, "time_optimize_s": t2 - t1, "time_analyse_s": time.perf_counter() - t2}
    return replace(out, diagnostics={**out.diagnostics, **timing})


def _output(
    problem: CalibProblem,
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    index: GraphIndex,
    trace: list[ConvergenceStep],
    status: Status,
    message: str,
) -> SolveOutput:
    """Assemble a :class:`SolveOutput`; a numerical failure of the marginals marks it 'failed'."""
    params = calib_params(problem)
    n = len(params)
    try:
        cov, info = calibration_information(graph, values, problem, index)
    except _NUMERICAL_ERRORS as err:
        cov, info = np.full((n, n), np.nan), np.zeros((n, n))
        status, message = "failed", one_line(f"marginal covariance failed: {err}")
    post_sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    obs = analyse_observability(info, params, post_sigma, problem.settings.observability)
    if status == "ok" and obs.degenerate:
        status, message = "degenerate", _degenerate_message(params, obs)
    return SolveOutput(
        status=status,
        message=message,
        sensors=assemble.sensor_estimates(problem, values, index, cov, obs.verdicts),
        odometry=assemble.odometry_estimate(problem, values, index, cov, obs.verdicts),
        trajectories=assemble.trajectory_estimates(problem, values, index),
        residuals=assemble.residual_blocks(graph, values, index),
        convergence=tuple(trace),
        final_cost=float(graph.error(values)),
        unobservable_directions=obs.descriptions,
        calib_param_names=tuple(p.label for p in params),
        calib_covariance=cov,
        data_information=info,
        data_sigma=assemble.data_sigma_dict(params, obs),
        diagnostics={
            "n_factors": float(graph.size()),
            "n_variables": float(values.size()),
            "rejected_planes": float(len(index.rejected_planes)),
            "gated_motions": float(index.gated_motions),
            "lm_iterations": float(max(len(trace) - 1, 0)),
        },
    )


def _degenerate_message(params: list[CalibParam], obs: ObservabilityResult) -> str:
    """Which parameters the priors decided and which the data cannot see."""
    decided = [p.label for p, d in zip(params, obs.prior_dominated, strict=True) if d]
    unseen = [p.label for p, v in zip(params, obs.verdicts, strict=True) if v == "unobservable"]
    parts = []
    if decided:
        parts.append("decided by priors: " + ", ".join(decided))
    if unseen:
        parts.append("unobservable from the data: " + ", ".join(unseen))
    return "; ".join(parts)


ReassociateFn = Callable[[SolveOutput], Association]


def solve_em(
    problem: CalibProblem, reassociate: ReassociateFn, settings: EMSettings | None = None
) -> SolveOutput:
    """EM refinement: alternate an E-step and an M-step until associations and parameters settle.

    M-step: :func:`solve`-like optimization from the current estimate (priors unchanged), in which
    GTSAM's robust noise models recompute every measurement's weight at each linearization
    (iteratively reweighted least squares, the fixed point of EM with those weights).
    E-step: ``reassociate(current output)`` re-associates the plane observations under the current
    calibration (the output carries poses, landmarks, extrinsics and the per-measurement robust
    weights in ``residuals['plane:<sensor>'].weights``) and returns planes plus landmark inits.
    Stops when no observation changed landmark (the M-step would repeat the last one), or when at
    most ``max_association_changes`` changed and every calibration parameter moved by less than
    ``param_change_tol`` tolerances in the M-step that followed; the trace has one
    'em' entry per round. Not converging within ``max_iterations`` rounds gives status 'failed'.
    """
    validate_problem(problem)
    em = settings if settings is not None else problem.settings.em
    params = calib_params(problem)
    current = problem
    out = _solve_from(problem, StartValues.from_problem(problem))
    trace = [ConvergenceStep(0, out.final_cost, 0.0, "em", 0)]
    for it in range(1, em.max_iterations + 1):
        if out.status == "failed":
            return replace(out, convergence=tuple(trace))
        assoc = reassociate(out)
        nxt = replace(current, planes=tuple(assoc.planes), landmarks=dict(assoc.landmarks))
        validate_problem(nxt)
        changes = count_association_changes(current.planes, nxt.planes)
        if changes == 0:  # the same problem again: the M-step would return the same optimum
            trace.append(ConvergenceStep(it, out.final_cost, 0.0, "em", 0))
            return replace(out, convergence=tuple(trace))
        new = _solve_from(nxt, _start_from(out, nxt))
        change = normalized_change(_user_vector(out), _user_vector(new), params)
        trace.append(ConvergenceStep(it, new.final_cost, change, "em", changes))
        out, current = new, nxt
        if changes <= em.max_association_changes and change <= em.param_change_tol:
            return replace(out, convergence=tuple(trace))
    msg = f"EM did not converge in {em.max_iterations} rounds"
    return replace(out, status="failed", message=msg, convergence=tuple(trace))


def _start_from(out: SolveOutput, problem: CalibProblem) -> StartValues:
    """Warm start at the previous estimate; landmarks from the E-step's inits."""
    return StartValues(
        {k: s.T_base_sensor for k, s in out.sensors.items()},
        np.array([out.odometry.params[n] for n in problem.odometry.param_names]),
        {k: t.T_odom_base for k, t in out.trajectories.items()},
        {k: np.asarray(v.coeffs_world, float) for k, v in problem.landmarks.items()},
        {k: s.time_offset_s for k, s in out.sensors.items()},
    )


def _user_vector(out: SolveOutput) -> np.ndarray:
    """(n,) user-order calibration vector of an output."""
    parts = []
    for s in out.sensors.values():
        parts.append(vec6_from_T(s.T_base_sensor))
        if "time_offset_s" in s.sigma:
            parts.append(np.array([s.time_offset_s]))
    parts.append(np.array(list(out.odometry.params.values())))
    return np.concatenate(parts)


def _measurement_key(p: PlaneMeasurement) -> tuple[str, int, str, bytes]:
    return (p.log, p.pose_index, p.sensor, np.round(np.asarray(p.coeffs, float), 9).tobytes())


def count_association_changes(
    before: tuple[PlaneMeasurement, ...], after: tuple[PlaneMeasurement, ...]
) -> int:
    """Observations whose landmark differs between two associations (added / removed ones count)."""
    a = {_measurement_key(p): p.landmark for p in before}
    b = {_measurement_key(p): p.landmark for p in after}
    return sum(1 for k in a.keys() | b.keys() if a.get(k) != b.get(k))
