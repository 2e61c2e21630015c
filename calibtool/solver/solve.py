"""Batch SCLAM: ``solve`` (one Levenberg-Marquardt optimization) and ``solve_em`` (EM refinement).

``solve`` validates the problem (malformed input raises :class:`SolverError`), builds the graph,
optimizes, takes the joint marginal of the calibration keys and judges observability from the
data alone. A degenerate or failing problem never raises: it comes back with ``status``
'degenerate' (some parameter decided by its prior) or 'failed' (no convergence, numerical failure).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from calibtool.errors import one_line
from calibtool.geometry import vec6_from_T
from calibtool.solver import assemble
from calibtool.solver.belief import JointBelief, joint_belief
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
from calibtool.solver.results import ConvergenceStep, SolveOutput, Status, Verdict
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
        status, message = "failed", "marginal covariance failed: " + one_line(str(err)).split(". ")[0]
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
        prior_dominated=tuple(p.label for p, d in zip(params, obs.prior_dominated, strict=True) if d),
        belief=_belief(graph, values, problem, index) if status != "failed" else None,
    )


def _belief(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, problem: CalibProblem, index: GraphIndex
) -> JointBelief | None:
    """The joint belief for planning; None when its marginals fail numerically (the solve stands)."""
    try:
        return joint_belief(graph, values, problem, index)
    except _NUMERICAL_ERRORS:
        return None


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
    'em' entry per round. An E-step that returns the association of a round two or more rounds
    back closes a cycle, which EM would repeat forever: it stops there and keeps the state of the
    cycle with the lowest cost (see :func:`_settle_cycle`). Not converging within
    ``max_iterations`` rounds gives status 'failed'.
    """
    validate_problem(problem)
    em = settings if settings is not None else problem.settings.em
    params = calib_params(problem)
    current = problem
    out = _solve_from(problem, StartValues.from_problem(problem))
    trace = [ConvergenceStep(0, out.final_cost, 0.0, "em", 0)]
    history = [_EMState(0, association_fingerprint(problem.planes), out)]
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
        fingerprint = association_fingerprint(nxt.planes)
        seen = [k for k, h in enumerate(history[:-1]) if h.fingerprint == fingerprint]
        if seen:  # the E-step came back to an earlier association: EM would go round for ever
            return _settle_cycle(history[seen[-1] :], params, trace, it, changes)
        new = _solve_from(nxt, _start_from(out, nxt))
        change = normalized_change(_user_vector(out), _user_vector(new), params)
        trace.append(ConvergenceStep(it, new.final_cost, change, "em", changes))
        out, current = new, nxt
        history.append(_EMState(it, fingerprint, out))
        if changes <= em.max_association_changes and change <= em.param_change_tol:
            return replace(out, convergence=tuple(trace))
    msg = f"EM did not converge in {em.max_iterations} rounds"
    return replace(out, status="failed", message=msg, convergence=tuple(trace))


# A cycle whose states differ by more than this many tolerances in a parameter leaves that parameter
# undecided between them by at least its tolerance: by definition no better than 'weak'.
_CYCLE_SPREAD_WEAK_TOLERANCES = 1.0


@dataclass(frozen=True, eq=False)
class _EMState:
    """One EM round's state: the association its M-step used and that M-step's output."""

    round: int
    fingerprint: frozenset[tuple[tuple[str, int, str, bytes], int]]
    out: SolveOutput


def _settle_cycle(
    cycle: list[_EMState],
    params: list[CalibParam],
    trace: list[ConvergenceStep],
    it: int,
    changes: int,
) -> SolveOutput:
    """Stop EM on a cycle of associations: keep its lowest-cost state (the latest on a tie).

    The status stays the kept M-step's. Parameters that differ between the cycle's states by more
    than their tolerance become at least 'weak', and the message names them with the spread.
    """
    costs = [s.out.final_cost for s in cycle]
    best = max((k for k, c in enumerate(costs) if c == min(costs)), default=len(cycle) - 1)
    kept = cycle[best].out
    spread = _spread_in_tolerances([_user_vector(s.out) for s in cycle], params)
    wide = [(p, d) for p, d in zip(params, spread, strict=True) if d > _CYCLE_SPREAD_WEAK_TOLERANCES]
    rounds = ", ".join(str(s.round) for s in cycle)
    note = (
        f"EM settled a cycle of length {len(cycle)} between the associations of rounds {rounds}: "
        f"round {it} came back to round {cycle[0].round}'s; kept round {cycle[best].round} "
        f"(lowest cost {costs[best]:.6g})"
    )
    if wide:
        note += (
            "; the cycle's states differ by more than the tolerance in "
            + ", ".join(f"{p.label} ({d:.3g} tolerances)" for p, d in wide)
            + ", judged at most weak"
        )
        kept = _at_most_weak(kept, [p for p, _ in wide])
    trace.append(ConvergenceStep(it, kept.final_cost, float(max(spread, default=0.0)), "em", changes))
    message = "; ".join(m for m in (kept.message, note) if m)
    diagnostics = {**kept.diagnostics, "em_cycle_length": float(len(cycle))}
    return replace(kept, message=message, convergence=tuple(trace), diagnostics=diagnostics)


def _spread_in_tolerances(vectors: list[np.ndarray], params: list[CalibParam]) -> np.ndarray:
    """(n,) largest difference of each parameter between any two of ``vectors``, in tolerances."""
    V = np.asarray(vectors, float)
    d = V - V[0]
    is_angle = np.array([p.group != "odometry" and p.name in ("roll", "pitch", "yaw") for p in params])
    d[:, is_angle] = (d[:, is_angle] + np.pi) % (2 * np.pi) - np.pi
    tol = np.array([p.tolerance for p in params])
    return np.asarray((d.max(axis=0) - d.min(axis=0)) / tol)


def _at_most_weak(out: SolveOutput, weak: list[CalibParam]) -> SolveOutput:
    """``out`` with each of ``weak`` judged 'weak' unless it was already 'weak' or 'unobservable'."""

    def demote(verdicts: dict[str, Verdict], group: str) -> dict[str, Verdict]:
        names = {p.name for p in weak if p.group == group}
        return {k: "weak" if k in names and v == "observable" else v for k, v in verdicts.items()}

    sensors = {k: replace(s, observability=demote(s.observability, k)) for k, s in out.sensors.items()}
    odometry = replace(out.odometry, observability=demote(out.odometry.observability, "odometry"))
    return replace(out, sensors=sensors, odometry=odometry)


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


def association_fingerprint(
    planes: tuple[PlaneMeasurement, ...],
) -> frozenset[tuple[tuple[str, int, str, bytes], int]]:
    """The association as a set of (measurement key, landmark) pairs; equal sets, equal problems."""
    return frozenset((_measurement_key(p), p.landmark) for p in planes)


def count_association_changes(
    before: tuple[PlaneMeasurement, ...], after: tuple[PlaneMeasurement, ...]
) -> int:
    """Observations whose landmark differs between two associations (added / removed ones count)."""
    a = {_measurement_key(p): p.landmark for p in before}
    b = {_measurement_key(p): p.landmark for p in after}
    return sum(1 for k in a.keys() | b.keys() if a.get(k) != b.get(k))
