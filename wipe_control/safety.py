"""Safety for trajectory execution: goal validation, sensor watchdog and run-time limits.

A goal is checked before it starts (joint names, finite values, increasing times, joint
limits, a sane contact window and force setpoint). While it runs, :class:`SafetyMonitor` aborts
on a normal force above the limit (25 N by default), a sensor that stopped arriving (watchdog,
0.2 s), or an end-effector tracking error above a bound. Every failure is a sentence a user can act
on; the caller stops the robot (zero base twist, arm held) and reports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wipe_sim.robot import ARM_JOINT_NAMES as ARM_JOINTS  # noqa: F401 (the controller's joint names)
from wipe_sim.robot import BASE_JOINT_NAMES as BASE_JOINTS  # noqa: F401
from wipe_sim.robot import JOINT_NAMES as STATE_JOINTS  # x = (r_x, r_y, ψ, q1..q7) of paper §V


class GoalError(ValueError):
    """A goal that cannot be executed; the message says why."""


@dataclass(frozen=True)
class Goal:
    """A validated goal: times (K,), states (K, 10) in :data:`STATE_JOINTS` order, velocities
    (K, 10) or None, the contact window (s) and the force setpoint (N)."""

    times: np.ndarray
    states: np.ndarray
    velocities: np.ndarray | None
    contact_window: tuple[float, float]
    force_setpoint: float


def validate_goal(
    joint_names: list[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None,
    contact_window: tuple[float, float],
    force_setpoint: float,
    force_limit: float,
    position_limits: tuple[np.ndarray, np.ndarray] | None = None,
    velocity_limits: np.ndarray | None = None,
) -> Goal:
    """Check a whole-body trajectory goal and return it in :data:`STATE_JOINTS` order.

    ``joint_names`` may list the ten joints in any order (as joint_trajectory_controller allows);
    ``positions``/``velocities`` are (K, len(joint_names)); ``velocities`` may be None.
    ``position_limits`` = (lower, upper) (10,) and ``velocity_limits`` (10,) (m/s, rad/s) in
    STATE_JOINTS order; infinite entries are unbounded. Given velocities and the knots' finite
    differences must stay within the velocity limits (the latter with :data:`SPEED_SLACK`).
    Raises :class:`GoalError` with the reason.
    """
    names = list(joint_names)
    if sorted(names) != sorted(STATE_JOINTS) or len(set(names)) != len(names):
        missing = [j for j in STATE_JOINTS if j not in names]
        extra = [j for j in names if j not in STATE_JOINTS]
        raise GoalError(
            f"trajectory joint names must be the 10 whole-body joints {list(STATE_JOINTS)}; "
            f"missing {missing}, unknown {extra}, duplicates {len(names) - len(set(names))}"
        )
    order = [names.index(j) for j in STATE_JOINTS]
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if times.ndim != 1 or times.size < 2:
        raise GoalError(f"trajectory needs at least 2 points, got {times.size}")
    if positions.shape != (times.size, len(names)):
        raise GoalError(f"every point needs {len(names)} positions; got an array of shape {positions.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
        raise GoalError("trajectory contains NaN or infinite times or positions")
    if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
        raise GoalError("time_from_start must start at >= 0 and increase strictly from point to point")
    states = positions[:, order]
    if velocities is not None:
        velocities = np.asarray(velocities, dtype=float)
        if velocities.shape != positions.shape or not np.all(np.isfinite(velocities)):
            raise GoalError("velocities must be finite and given for every joint of every point, or for none")
        velocities = velocities[:, order]
    if position_limits is not None:
        lower, upper = position_limits
        tol = 1e-6
        bad = np.flatnonzero(np.any((states < lower - tol) | (states > upper + tol), axis=0))
        if bad.size:
            j = int(bad[0])
            raise GoalError(
                f"trajectory leaves the limits of {STATE_JOINTS[j]} [{lower[j]:.3f}, {upper[j]:.3f}]: "
                f"range [{states[:, j].min():.3f}, {states[:, j].max():.3f}]"
            )
    if velocity_limits is not None:
        _check_speeds(times, states, velocities, np.asarray(velocity_limits, dtype=float))
    t0, t1 = (float(c) for c in contact_window)
    if not (np.isfinite(t0) and np.isfinite(t1) and times[0] <= t0 <= t1 <= times[-1]):
        raise GoalError(
            f"contact window [{t0}, {t1}] must satisfy start <= end within the trajectory [{times[0]}, {times[-1]}] s"
        )
    if not (np.isfinite(force_setpoint) and 0.0 < force_setpoint < force_limit):
        raise GoalError(f"force setpoint {force_setpoint} N must be > 0 and below the force limit {force_limit} N")
    return Goal(times, states, velocities, (t0, t1), float(force_setpoint))


SPEED_SLACK = 1.05  # finite differences of the knots may exceed a velocity limit by 5 %


def _check_speeds(times: np.ndarray, states: np.ndarray, velocities: np.ndarray | None, limits: np.ndarray) -> None:
    """Raise GoalError where a given velocity or a knot-to-knot speed exceeds its joint's limit."""
    implied = np.abs(np.diff(states, axis=0)) / np.diff(times)[:, None]  # (K-1, 10)
    for what, speeds, slack in (("velocities", velocities, 1.0 + 1e-6), ("implied", implied, SPEED_SLACK)):
        if speeds is None:
            continue
        ratio = np.abs(speeds) / limits
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, j] > slack:
            if what == "velocities":
                where = f"points[{k}].velocities of {STATE_JOINTS[j]} is {speeds[k, j]:.4g}"
            else:
                where = (
                    f"points[{k}] -> points[{k + 1}] moves {STATE_JOINTS[j]} at {speeds[k, j]:.4g} "
                    f"(a jump of {states[k + 1, j] - states[k, j]:.4g} in {times[k + 1] - times[k]:.4g} s)"
                )
            raise GoalError(f"trajectory too fast: {where}, over the URDF's velocity limit {limits[j]:.4g}")


class Watchdog:
    """Ages of the latest message on each watched stream, on a monotonic clock passed in.

    A stream never heard counts as silent once ``first_timeout`` (default: ``timeout``) has passed
    since ``start`` (e.g. when a goal arrived; None: from the beginning of time).
    """

    def __init__(
        self, timeout: float, streams: tuple[str, ...], start: float | None = None, first_timeout: float | None = None
    ) -> None:
        if not timeout > 0:
            raise ValueError(f"watchdog timeout must be > 0, got {timeout}")
        self.timeout = float(timeout)
        self.first_timeout = self.timeout if first_timeout is None else float(first_timeout)
        self.start = start
        self.last: dict[str, float | None] = {s: None for s in streams}

    def all_heard(self) -> bool:
        """Whether every stream has delivered at least one message."""
        return all(t is not None for t in self.last.values())

    def feed(self, stream: str, now: float) -> None:
        """Record that ``stream`` delivered a message at ``now``."""
        self.last[stream] = now

    def stale(self, now: float) -> list[str]:
        """The streams silent for longer than the timeout (or never heard), as readable phrases."""
        out = []
        for s, t in self.last.items():
            if t is None:
                if self.start is None or now - self.start > self.first_timeout:
                    out.append(f"{s} (never received)")
            elif now - t > self.timeout:
                out.append(f"{s} (silent for {now - t:.3f} s)")
        return out


@dataclass(frozen=True)
class SafetyLimits:
    """Run-time limits of :class:`SafetyMonitor`."""

    force_limit: float = 25.0
    """Abort when the measured normal force exceeds this (N) for ``force_limit_hold``."""
    force_limit_hold: float = 0.03
    """Seconds the force must stay above ``force_limit`` before the abort. One sample of an impact
    can read 30+ N for a few ms without loading anything; a press that stays does abort."""
    watchdog_timeout: float = 0.2
    """Abort when joint states or the wrench have been silent this long (s)."""
    tracking_error_bound: float = 0.05
    """Abort when the end-effector position error exceeds this (m) near the table: in the contact
    window and ``contact_margin`` seconds around it (descent and lift)."""
    transit_tracking_error_bound: float = 0.15
    """The same bound while the pad is in the air, away from the table (m): driving with
    piecewise-constant planned velocities, the base lags its plan by centimetres."""
    contact_margin: float = 1.5
    """Seconds before and after the contact window in which the tight bound already applies."""
    first_message_timeout: float = 2.0
    """How long a goal waits for the first message of a stream it has never heard (s): a node
    that has just started may still be discovering its publishers."""

    def __post_init__(self) -> None:
        if not (
            self.force_limit > 0
            and self.force_limit_hold >= 0
            and self.watchdog_timeout > 0
            and self.tracking_error_bound > 0
            and self.transit_tracking_error_bound > 0
            and self.contact_margin >= 0
            and self.first_message_timeout > 0
        ):
            raise ValueError(f"safety limits must be positive, got {self}")


@dataclass
class SafetyMonitor:
    """Checks the limits every control tick; :meth:`check` returns the abort reason or None."""

    limits: SafetyLimits
    streams: tuple[str, ...]
    start: float | None = None
    """When watching began, on the watchdog's clock (see :class:`Watchdog`)."""
    watchdog: Watchdog = field(init=False)
    over_since: float | None = None
    """When the force went above the limit (watchdog clock), None while below it."""

    def __post_init__(self) -> None:
        self.watchdog = Watchdog(
            self.limits.watchdog_timeout, self.streams, self.start, self.limits.first_message_timeout
        )

    def watchdog_reason(self, now: float) -> str | None:
        """Why the watchdog fires at ``now``, or None."""
        stale = self.watchdog.stale(now)
        return f"watchdog ({self.limits.watchdog_timeout} s): no data on " + ", ".join(stale) if stale else None

    def check(self, now: float, force: float, tracking_error: float, near_table: bool = True) -> str | None:
        """``now`` on the watchdog's clock; ``force`` the normal force (N); ``tracking_error`` (m);
        ``near_table``: the tight tracking bound applies (else the transit bound)."""
        reason = self.watchdog_reason(now)
        if reason:
            return reason
        if not np.isfinite(force):
            return "measured force is not finite"
        if abs(force) > self.limits.force_limit:
            self.over_since = now if self.over_since is None else self.over_since
            if now - self.over_since >= self.limits.force_limit_hold:
                return (
                    f"normal force {force:.1f} N exceeds the limit of {self.limits.force_limit} N "
                    f"(for {now - self.over_since:.3f} s)"
                )
        else:
            self.over_since = None
        bound = self.limits.tracking_error_bound if near_table else self.limits.transit_tracking_error_bound
        if not np.isfinite(tracking_error) or tracking_error > bound:
            where = "near the table" if near_table else "in transit"
            return f"end-effector tracking error {tracking_error:.3f} m exceeds the bound of {bound} m ({where})"
        return None
