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
from calibtool.geometry import PARAM_NAMES_6DOF, vec6_from_T
from calibtool.solver import assemble
from calibtool.solver.belief import JointBelief, joint_belief
from calibtool.solver.calibration import (
    calib_params,
    calib_vector,
    calibration_information,
    normalized_change,
)
from calibtool.solver.graph import (
    BIAS_KEY,
    GraphIndex,
    StartValues,
    build_graph,
    orient_landmarks,
    without_factors,
)
from calibtool.solver.lm import LMOutcome, levenberg_marquardt, total_error
from calibtool.solver.noise import residual_scales
from calibtool.solver.observability import CalibParam, ObservabilityResult, analyse_observability
from calibtool.solver.odometry import OdometryIntegrator, excitation
from calibtool.solver.problem import Association, CalibProblem, PlaneMeasurement
from calibtool.solver.results import ConvergenceStep, ResidualBlock, SolveOutput, Status, Verdict
from calibtool.solver.settings import EMSettings
from calibtool.solver.validate import validate_problem

_NUMERICAL_ERRORS = (RuntimeError, ValueError, np.linalg.LinAlgError)

Fingerprint = frozenset[frozenset[tuple[str, int, str, bytes]]]
"""An association as a partition of the plane measurements (see :func:`association_fingerprint`)."""


def solve(problem: CalibProblem) -> SolveOutput:
    """Optimize the whole problem from its initial values; see the module docstring."""
    validate_problem(problem)
    return _solve_from(problem, StartValues.from_problem(problem))


def _optimize(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, problem: CalibProblem, index: GraphIndex
) -> tuple[LMOutcome, list[ConvergenceStep]]:
    """Levenberg-Marquardt, recording cost and calibration change per accepted step. The plane
    factors are evaluated all at once (``index.planes``) instead of through the graph's callbacks."""
    params = calib_params(problem)
    rest = without_factors(graph, index.planes.factor_ids)
    trace = [ConvergenceStep(0, total_error(rest, [index.planes], values), 0.0)]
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
    outcome = levenberg_marquardt(rest, values, key_dims, problem.settings.optimizer, record, [index.planes])
    return outcome, trace


def _solve_from(problem: CalibProblem, start: StartValues) -> SolveOutput:
    """Build, optimize and analyse, starting at ``start`` (priors stay those of the problem).

    With ``settings.noise_fit`` on, a measurement group whose residuals are wider than its noise
    model says has its sigmas widened and the problem is optimized again from the last estimate
    (``NoiseFit``); the output's ``noise_scale`` holds the scales used.
    """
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
    fit = problem.settings.noise_fit
    refits = fit.max_rounds if fit.use else 0
    trace: list[ConvergenceStep] = []
    blocks: dict[str, ResidualBlock] | None = None
    for round_ in range(refits + 1):
        graph, values, index = build_graph(problem, start, integrators)
        t1 = time.perf_counter()
        try:
            outcome, steps = _optimize(graph, values, problem, index)
        except _NUMERICAL_ERRORS as err:
            msg = one_line(f"optimization failed: {err}")
            return _output(problem, graph, values, index, trace, "failed", msg)
        trace += steps if not trace else steps[1:]
        blocks = None
        if not outcome.converged or round_ == refits:
            break
        blocks = assemble.residual_blocks(graph, outcome.values, index)
        widen = _widening(problem, blocks)
        if not widen:
            break
        merged = {**problem.noise_scale, **widen}
        problem = replace(problem, noise_scale={g: k for g, k in merged.items() if max(k) > 1.0})
        start = _start_from_values(outcome.values, index, start)
    t2 = time.perf_counter()
    status: Status = "ok" if outcome.converged else "failed"
    message = "" if outcome.converged else outcome.message
    out = _output(problem, graph, outcome.values, index, trace, status, message, blocks)
    timing = {"time_build_s": t1 - t0, "time_optimize_s": t2 - t1, "time_analyse_s": time.perf_counter() - t2}
    return replace(out, diagnostics={**out.diagnostics, **timing}, noise_scale=dict(problem.noise_scale))


_FITTED_GROUPS = ("odometry", "motion:", "plane:")


def _widening(problem: CalibProblem, blocks: dict[str, ResidualBlock]) -> dict[str, tuple[float, ...]]:
    """New total scales (per whitened component, within [1, max_scale]) of the measurement groups
    whose residuals call for a change by more than ``refit_above`` either way; {} when none does.

    A scale carried from an earlier solve (an EM round that still had wrong associations) shrinks
    back as the residuals narrow, never below 1."""
    fit = problem.settings.noise_fit
    whitened = {g: b.whitened for g, b in blocks.items() if g.startswith(_FITTED_GROUPS)}
    out = {}
    for group, scale in residual_scales(whitened, fit).items():
        old = np.asarray(problem.noise_scale.get(group, np.ones_like(scale)), float)
        new = np.clip(old * scale, 1.0, fit.max_scale)
        ratio = new / old
        if np.any((ratio > fit.refit_above) | (ratio < 1.0 / fit.refit_above)):
            out[group] = tuple(float(v) for v in new)
    return out


def _start_from_values(values: gtsam.Values, index: GraphIndex, start: StartValues) -> StartValues:
    """Warm start at an optimization's values (landmarks without measurements keep ``start``'s)."""
    return StartValues(
        {k: values.atPose3(key).matrix() for k, key in index.extrinsic_keys.items()},
        np.asarray(values.atVector(BIAS_KEY), float),
        {
            log: np.array([values.atPose3(int(k)).matrix() for k in keys])
            for log, keys in index.pose_keys.items()
        },
        {
            **start.landmarks,
            **{
                k: np.asarray(values.atOrientedPlane3(key).planeCoefficients(), float).reshape(4)
                for k, key in index.landmark_keys.items()
            },
        },
        {
            **start.time_offset_s,
            **{k: float(values.atVector(key)[0]) for k, key in index.time_offset_keys.items()},
        },
    )


def _output(
    problem: CalibProblem,
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    index: GraphIndex,
    trace: list[ConvergenceStep],
    status: Status,
    message: str,
    residuals: dict[str, ResidualBlock] | None = None,
) -> SolveOutput:
    """Assemble a :class:`SolveOutput`; a numerical failure of the marginals marks it 'failed'.
    ``residuals``: the residual blocks at ``values`` when already computed."""
    params = calib_params(problem)
    n = len(params)
    try:
        cov, info = calibration_information(graph, values, problem, index)
    except _NUMERICAL_ERRORS as err:
        cov, info = np.full((n, n), np.nan), np.zeros((n, n))
        status, message = "failed", "marginal covariance failed: " + one_line(str(err)).split(". ")[0]
    post_sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    obs = analyse_observability(info, params, post_sigma, problem.settings.observability)
    if status == "ok" and (obs.degenerate or "weak" in obs.verdicts):
        status, message = "degenerate", _degenerate_message(params, obs)
    return SolveOutput(
        status=status,
        message=message,
        sensors=assemble.sensor_estimates(problem, values, index, cov, obs.verdicts),
        odometry=assemble.odometry_estimate(problem, values, index, cov, obs.verdicts),
        trajectories=assemble.trajectory_estimates(problem, values, index),
        residuals=residuals if residuals is not None else assemble.residual_blocks(graph, values, index),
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
    """Which parameters the priors decided, which the data cannot see and which they see only weakly."""
    decided = [p.label for p, d in zip(params, obs.prior_dominated, strict=True) if d]
    unseen = [p.label for p, v in zip(params, obs.verdicts, strict=True) if v == "unobservable"]
    weak = [
        f"{p.label} ({s / p.tolerance:.1f} tolerances)"
        for p, v, s in zip(params, obs.verdicts, obs.data_sigma, strict=True)
        if v == "weak" and p.label not in decided
    ]
    parts = []
    if decided:
        parts.append("decided by priors: " + ", ".join(decided))
    if unseen:
        parts.append("unobservable from the data: " + ", ".join(unseen))
    if weak:
        parts.append(
            "determined by the data only to more than one tolerance (data-only sigma): " + ", ".join(weak)
        )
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
    cycle with the lowest cost (see :func:`_settle`). Not settling within ``max_iterations`` rounds
    is judged the same way over the last half of the rounds: the lowest-cost state, with the
    parameters those rounds disagree on by more than a tolerance at most 'weak' (so 'degenerate'),
    and the message says so.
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
        nxt = replace(
            current,
            planes=tuple(assoc.planes),
            landmarks=dict(assoc.landmarks),
            noise_scale=out.noise_scale,
        )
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
    tail = history[max(1, len(history) - max(2, (len(history) + 1) // 2)) :]
    per_round = ", ".join(str(c.association_changes) for c in trace[-len(tail) :])
    lead = (
        f"EM did not settle in {em.max_iterations} rounds (association changes per round "
        f"{per_round}): judged over its last {len(tail)} rounds {tail[0].round}-{tail[-1].round}"
    )
    return _settle(tail, params, trace, lead, {"em_unsettled_rounds": float(len(tail))})


# A cycle whose states differ by more than this many tolerances in a parameter leaves that parameter
# undecided between them by at least its tolerance: by definition no better than 'weak'.
_CYCLE_SPREAD_WEAK_TOLERANCES = 1.0


@dataclass(frozen=True, eq=False)
class _EMState:
    """One EM round's state: the association its M-step used and that M-step's output."""

    round: int
    fingerprint: Fingerprint
    out: SolveOutput


def _settle_cycle(
    cycle: list[_EMState],
    params: list[CalibParam],
    trace: list[ConvergenceStep],
    it: int,
    changes: int,
) -> SolveOutput:
    """Stop EM on a cycle of associations (see :func:`_settle`)."""
    rounds = ", ".join(str(s.round) for s in cycle)
    lead = (
        f"EM settled a cycle of length {len(cycle)} between the associations of rounds {rounds}: "
        f"round {it} came back to round {cycle[0].round}'s"
    )
    return _settle(cycle, params, trace, lead, {"em_cycle_length": float(len(cycle))}, (it, changes))


def _settle(
    states: list[_EMState],
    params: list[CalibParam],
    trace: list[ConvergenceStep],
    lead: str,
    diagnostics: dict[str, float],
    step: tuple[int, int] | None = None,
) -> SolveOutput:
    """Stop EM among ``states`` (a cycle, or the last rounds of an EM that did not settle): keep the
    lowest-cost state (the latest on a tie).

    Parameters that differ between the states by more than their tolerance become at least 'weak',
    and the message names them with the spread; an 'ok' kept state then becomes 'degenerate' (a
    weak parameter is never under 'ok'). Otherwise the status stays the kept M-step's: the
    associations that still change do not move the calibration by a tolerance. ``step`` (round,
    association changes): the trace entry of the round that stopped EM, when it ran no M-step.
    """
    costs = [s.out.final_cost for s in states]
    best = max((k for k, c in enumerate(costs) if c == min(costs)), default=len(states) - 1)
    kept = states[best].out
    spread = _spread_in_tolerances([_user_vector(s.out) for s in states], params)
    wide = [(p, d) for p, d in zip(params, spread, strict=True) if d > _CYCLE_SPREAD_WEAK_TOLERANCES]
    note = f"{lead}; kept round {states[best].round} (lowest cost {costs[best]:.6g})"
    if wide:
        note += (
            "; those states differ by more than the tolerance in "
            + ", ".join(f"{p.label} ({d:.3g} tolerances)" for p, d in wide)
            + ", judged at most weak"
        )
        kept = _at_most_weak(kept, [p for p, _ in wide])
        half = np.array(
            [
                0.5 * d * p.tolerance if d > _CYCLE_SPREAD_WEAK_TOLERANCES else 0.0
                for p, d in zip(params, spread, strict=True)
            ]
        )
        kept = _with_spread(kept, half)
        note += " (their sigmas include half that spread)"
    if step is not None:
        trace.append(
            ConvergenceStep(step[0], kept.final_cost, float(max(spread, default=0.0)), "em", step[1])
        )
    message = "; ".join(m for m in (kept.message, note) if m)
    return replace(
        kept, message=message, convergence=tuple(trace), diagnostics={**kept.diagnostics, **diagnostics}
    )


def _spread_in_tolerances(vectors: list[np.ndarray], params: list[CalibParam]) -> np.ndarray:
    """(n,) largest difference of each parameter between any two of ``vectors``, in tolerances."""
    V = np.asarray(vectors, float)
    d = V - V[0]
    is_angle = np.array([p.group != "odometry" and p.name in ("roll", "pitch", "yaw") for p in params])
    d[:, is_angle] = (d[:, is_angle] + np.pi) % (2 * np.pi) - np.pi
    tol = np.array([p.tolerance for p in params])
    return np.asarray((d.max(axis=0) - d.min(axis=0)) / tol)


def _with_spread(out: SolveOutput, half_spread: np.ndarray) -> SolveOutput:
    """``out`` with each parameter's sigma grown to ``sqrt(sigma^2 + half_spread^2)`` (user units,
    ``calib_param_names`` order), its covariance rows and columns scaled alike (correlations kept)."""
    C = out.calib_covariance
    sigma = np.sqrt(np.clip(np.diag(C), 0.0, None))
    f = np.where(sigma > 0, np.sqrt(sigma**2 + half_spread**2) / np.where(sigma > 0, sigma, 1.0), 1.0)
    at = {label: k for k, label in enumerate(out.calib_param_names)}

    def scaled(
        owner: str, names: list[str], cov: np.ndarray, sig: dict[str, float]
    ) -> tuple[np.ndarray, dict[str, float]]:
        fs = np.array([f[at[f"{owner}.{n}"]] for n in names])
        return cov * fs[:, None] * fs[None, :], {k: v * f[at[f"{owner}.{k}"]] for k, v in sig.items()}

    sensors = {}
    for name, sol in out.sensors.items():
        names = list(PARAM_NAMES_6DOF) + (["time_offset_s"] if sol.covariance.shape[0] == 7 else [])
        cov, sig = scaled(name, names, sol.covariance, sol.sigma)
        sensors[name] = replace(sol, covariance=cov, sigma=sig)
    o = out.odometry
    cov, sig = scaled("odometry", list(o.params), o.covariance, o.sigma)
    return replace(
        out,
        calib_covariance=C * f[:, None] * f[None, :],
        sensors=sensors,
        odometry=replace(o, covariance=cov, sigma=sig),
    )


def _at_most_weak(out: SolveOutput, weak: list[CalibParam]) -> SolveOutput:
    """``out`` with each of ``weak`` judged 'weak' unless it was already 'weak' or 'unobservable'."""

    def demote(verdicts: dict[str, Verdict], group: str) -> dict[str, Verdict]:
        names = {p.name for p in weak if p.group == group}
        return {k: "weak" if k in names and v == "observable" else v for k, v in verdicts.items()}

    sensors = {k: replace(s, observability=demote(s.observability, k)) for k, s in out.sensors.items()}
    odometry = replace(out.odometry, observability=demote(out.odometry.observability, "odometry"))
    status: Status = "degenerate" if out.status == "ok" and weak else out.status
    return replace(out, sensors=sensors, odometry=odometry, status=status)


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


def association_fingerprint(planes: tuple[PlaneMeasurement, ...]) -> Fingerprint:
    """The association as a partition of the measurements into landmarks, whatever the landmarks'
    numbering (an E-step numbers them afresh); equal partitions, equal problems."""
    groups: dict[tuple[str, int], set[tuple[str, int, str, bytes]]] = {}
    for p in planes:
        groups.setdefault((p.log, p.landmark), set()).add(_measurement_key(p))
    return frozenset(frozenset(g) for g in groups.values())


def count_association_changes(
    before: tuple[PlaneMeasurement, ...], after: tuple[PlaneMeasurement, ...]
) -> int:
    """Observations whose grouping changed between two associations, whatever the numbering.

    Each landmark of one is matched to the landmark most of its members had in the other; members
    elsewhere (and measurements added or removed) count as changed. The larger count of both
    directions is returned, so splits and merges both count.
    """
    a = {_measurement_key(p): (p.log, p.landmark) for p in before}
    b = {_measurement_key(p): (p.log, p.landmark) for p in after}
    keys = sorted(a.keys() | b.keys())
    old, new = _coded([a.get(k) for k in keys]), _coded([b.get(k) for k in keys])
    return max(_one_way_changes(old, new), _one_way_changes(new, old))


def _coded(labels: list[tuple[str, int] | None]) -> np.ndarray:
    """Labels as integers (-1 for None), numbered by first appearance."""
    codes: dict[tuple[str, int], int] = {}
    return np.array([-1 if x is None else codes.setdefault(x, len(codes)) for x in labels], np.int64)


def _one_way_changes(old: np.ndarray, new: np.ndarray) -> int:
    changed = 0
    for lm in np.unique(new):
        members = old[new == lm]
        if lm < 0:
            changed += int(np.sum(members >= 0))
            continue
        vals, counts = np.unique(members, return_counts=True)
        changed += int(len(members) - counts.max()) if vals[np.argmax(counts)] >= 0 else len(members)
    return changed
