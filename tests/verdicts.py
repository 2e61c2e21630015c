"""The status rule checked from outside: ``ok`` exactly when no estimated parameter is weak,
unobservable or decided by its prior; only weak parameters from an expected set."""

from __future__ import annotations

from collections.abc import Iterable

from calibtool.result import CalibrationResult, Observability

ODOMETRY_SCALES = ("odometry.linear_scale", "odometry.angular_scale", "odometry.curvature_radpm")


def assert_only_weak(result: CalibrationResult, allowed: Iterable[str]) -> set[str]:
    """Nothing undetermined; every weak parameter in ``allowed``; status ``degenerate`` if any is weak,
    else ``ok``. Returns the weak labels."""
    params = result.parameters()
    weak = {p.label for p in params if p.verdict is Observability.WEAK}
    unseen = {p.label for p in params if p.verdict is Observability.UNOBSERVABLE}
    assert not unseen and not result.decided_by_prior, (unseen, result.decided_by_prior)
    assert weak <= set(allowed), f"weak beyond {sorted(allowed)}: {sorted(weak - set(allowed))}"
    assert result.status.value == ("degenerate" if weak else "ok"), (result.status, weak, result.notes)
    return weak
