"""Whole-body trajectory tracking with admittance along the table normal (paper §V, "Feedback control").

The pieces, each usable alone:

- :class:`TrajectoryReference` samples the planned JointTrajectory at time t (piecewise linear, or
  cubic: Hermite with the message's velocities, else shape-preserving PCHIP so the samples never
  overshoot the knots and the joint limits they satisfy).
- :func:`unicycle_tracking`: base commands (u_r, u_ψ) for the unicycle of paper eq. (6), the
  trajectory's feedforward plus the feedback law of Kanayama et al. (ICRA 1990) on the pose error.
- :class:`WholeBodyKinematics`: p_e(x), R_e(x) and the Jacobian of the ``wiper`` frame (Pinocchio on
  the shared URDF).
- :class:`WipeController`: one control tick: sample the plan, run the admittance law of
  :mod:`wipe_control.admittance` on the measured normal force, map the pad offset, together with
  the pad error the base's own tracking error causes, to arm joints through the arm Jacobian
  (Gauss-Newton steps, damped near singularities, joints clamped at their limits), compute the
  base twist and check the safety limits of :mod:`wipe_control.safety`. Errors compare the
  measurement with the plan at the measurement's own time stamp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator, make_interp_spline

from wipe_control.admittance import AdmittanceGains, NormalAdmittance, force_setpoint
from wipe_control.safety import STATE_JOINTS, Goal, SafetyLimits, SafetyMonitor

YAW = STATE_JOINTS.index("base_yaw")
ARM = slice(3, 10)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-π, π)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class TrajectoryReference:
    """The planned whole-body trajectory x_ref(t), ẋ_ref(t) for t in [times[0], times[-1]].

    Before the first knot the plan holds its first state, after the last its last state, both at rest.
    """

    def __init__(
        self, times: np.ndarray, states: np.ndarray, velocities: np.ndarray | None = None, method: str = "cubic"
    ) -> None:
        times = np.asarray(times, dtype=float)
        states = np.array(states, dtype=float)
        states[:, YAW] = np.unwrap(states[:, YAW])  # a yaw crossing ±π must not spin the base around
        if method == "linear":
            self.spline = make_interp_spline(times, states, k=1)
        elif method == "cubic":
            self.spline = (
                CubicHermiteSpline(times, states, velocities, axis=0)
                if velocities is not None
                else PchipInterpolator(times, states, axis=0)
            )
        else:
            raise ValueError(f"interpolation must be 'linear' or 'cubic', got {method!r}")
        self.d_spline = self.spline.derivative()
        self.i_spline = self.spline.antiderivative()
        self.t0, self.t1 = float(times[0]), float(times[-1])
        self._i0 = np.asarray(self.i_spline(self.t0), dtype=float)

    @property
    def duration(self) -> float:
        return self.t1

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(x_ref, ẋ_ref) at time ``t``, each (10,)."""
        tc = min(max(t, self.t0), self.t1)
        x = np.asarray(self.spline(tc), dtype=float)
        xd = np.asarray(self.d_spline(tc), dtype=float) if self.t0 < t < self.t1 else np.zeros_like(x)
        return x, xd

    def _position(self, t: float) -> np.ndarray:
        """x_ref(t) alone (no velocity), the first and last states held outside the plan."""
        return np.asarray(self.spline(min(max(t, self.t0), self.t1)), dtype=float)

    def integral(self, t: float) -> np.ndarray:
        """∫ x_ref from t0 to ``t`` (10,), the held first and last states counted outside the plan."""
        tc = min(max(t, self.t0), self.t1)
        inside = np.asarray(self.i_spline(tc), dtype=float) - self._i0
        return inside if t == tc else inside + (t - tc) * self._position(tc)

    def sample_averaged(self, t: float, width: float) -> tuple[np.ndarray, np.ndarray]:
        """(x̄, x̄̇) of the moving average x̄(t) = (1/w) ∫ x_ref over [t − w/2, t + w/2], w = ``width``:
        a velocity step Δv of the plan becomes a ramp of Δv / w over w, centred on the step, and
        x̄ stays within Δv w / 8 of x_ref. ``width`` 0 gives :meth:`sample`."""
        if width <= 0:
            return self.sample(t)
        a, b = t - 0.5 * width, t + 0.5 * width
        return (self.integral(b) - self.integral(a)) / width, (self._position(b) - self._position(a)) / width


@dataclass(frozen=True)
class UnicycleGains:
    """Feedback gains and command limits of :func:`unicycle_tracking`."""

    k_x: float = 2.0
    """Along-track gain (1/s)."""
    k_y: float = 100.0
    """Cross-track gain (1/m², multiplied by the reference speed). The linearized cross-track error
    obeys ë_y + k_ψ ė_y + u_r_ref² k_y e_y = 0: k_y = k_ψ² / (4 · 0.15²) damps it critically at the
    paper's wiping speed of 0.15 m/s."""
    k_psi: float = 3.0
    """Heading gain (1/s)."""
    max_linear: float = 0.5
    """|u_r| limit (m/s)."""
    max_angular: float = 1.0
    """|u_ψ| limit (rad/s)."""


def unicycle_tracking(
    pose: np.ndarray, pose_ref: np.ndarray, pose_ref_dot: np.ndarray, gains: UnicycleGains
) -> tuple[float, float]:
    """Base command (u_r, u_ψ) tracking (r_x, r_y, ψ)_ref for the unicycle of paper eq. (6).

    Feedforward from eq. (6) inverted: u_r_ref = ṙ_x cos ψ_ref + ṙ_y sin ψ_ref, u_ψ_ref = ψ̇_ref; feedback
    of Kanayama et al. (1990) on the error in the robot frame (e_x, e_y, e_ψ):
    u_r = u_r_ref cos e_ψ + k_x e_x,  u_ψ = u_ψ_ref + u_r_ref k_y e_y + k_ψ sin e_ψ
    (k_ψ is not scaled by the reference speed, so a standing base still corrects its heading).
    """
    x, y, psi = pose
    xr, yr, psir = pose_ref
    c, s = np.cos(psi), np.sin(psi)
    e_x = c * (xr - x) + s * (yr - y)
    e_y = -s * (xr - x) + c * (yr - y)
    e_psi = float(wrap_angle(psir - psi))
    u_r_ref = pose_ref_dot[0] * np.cos(psir) + pose_ref_dot[1] * np.sin(psir)
    u_psi_ref = pose_ref_dot[2]
    u_r = u_r_ref * np.cos(e_psi) + gains.k_x * e_x
    u_psi = u_psi_ref + u_r_ref * gains.k_y * e_y + gains.k_psi * np.sin(e_psi)
    return (
        float(np.clip(u_r, -gains.max_linear, gains.max_linear)),
        float(np.clip(u_psi, -gains.max_angular, gains.max_angular)),
    )


class WholeBodyKinematics:
    """Forward kinematics and Jacobian of a URDF frame as functions of the 10-D state x (Pinocchio).

    The URDF's base joints (base_x, base_y prismatic; base_yaw revolute or continuous) make the base
    part of the kinematic tree, so one model gives p_e(x), R_e(x) of the whole body.
    """

    def __init__(self, urdf_path: str, frame: str = "wiper") -> None:
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        self.data = self.model.createData()
        if not self.model.existFrame(frame):
            raise ValueError(f"URDF {urdf_path} has no frame {frame!r}")
        self.frame_id = self.model.getFrameId(frame)
        missing = [j for j in STATE_JOINTS if not self.model.existJointName(j)]
        if missing:
            raise ValueError(f"URDF {urdf_path} lacks the joints {missing}")
        joints = [self.model.joints[self.model.getJointId(j)] for j in STATE_JOINTS]
        self.idx_q = np.array([jt.idx_q for jt in joints])
        self.idx_v = np.array([jt.idx_v for jt in joints])
        self.continuous = np.array([jt.nq == 2 for jt in joints])  # continuous joints: q = (cos, sin)
        lower, upper = self.model.lowerPositionLimit[self.idx_q], self.model.upperPositionLimit[self.idx_q]
        bounded = ~self.continuous & (lower < upper) & (upper - lower < 1e10)
        self.position_limits = (np.where(bounded, lower, -np.inf), np.where(bounded, upper, np.inf))
        velocity = self.model.velocityLimit[self.idx_v]
        self.velocity_limits = np.where(velocity > 0, velocity, np.inf)  # (10,) rad/s or m/s; 0 in a URDF: none

    def q(self, x: np.ndarray) -> np.ndarray:
        """Pinocchio configuration for state x (10,)."""
        q = pin.neutral(self.model)
        q[self.idx_q] = np.where(self.continuous, np.cos(x), x)
        q[self.idx_q[self.continuous] + 1] = np.sin(x[self.continuous])
        return q

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p_e, R_e) of the frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, self.q(x))
        oMf = self.data.oMf[self.frame_id]
        return oMf.translation.copy(), oMf.rotation.copy()

    def pose_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_e, R_e, J) with J (6, 10) the frame's (linear; angular) velocity in world-aligned axes
        per unit rate of each state coordinate."""
        q = self.q(x)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        oMf = self.data.oMf[self.frame_id]
        return oMf.translation.copy(), oMf.rotation.copy(), J[:, self.idx_v]


def level_long_axis(R: np.ndarray, up: np.ndarray, weight: float = 1.0) -> np.ndarray:
    """R turned by the smallest rotation that brings its y axis (the pad's 30 cm side) level, i.e.
    perpendicular to the unit vector ``up``, scaled by ``weight`` in [0, 1]: the roll about the
    pad's x axis goes, the pitch about its y axis stays."""
    y = R[:, 1]
    y_level = y - (y @ up) * up
    axis = np.cross(y, y_level / np.linalg.norm(y_level))
    sin_angle = np.linalg.norm(axis)
    if sin_angle < 1e-12 or weight <= 0.0:
        return R
    return pin.exp3(axis / sin_angle * (weight * np.arcsin(min(sin_angle, 1.0)))) @ R


def damped_pinv(J: np.ndarray, damping: float, threshold: float) -> np.ndarray:
    """Damped least-squares inverse V diag(σ / (σ² + λ²)) Uᵀ of J = U diag(σ) Vᵀ, with the damping
    switched on only near a singularity: λ² = damping² (1 − (σ_min / threshold)²) when
    σ_min < threshold, else 0 (Chiaverini, Egeland, Kanestrøm 1991). Away from singularities it is the
    exact pseudo-inverse; near one (e.g. the iiwa's q2 = 0, joints 1 and 3 aligned) joint steps stay
    bounded instead of blowing up."""
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    s_min = sigma[-1]
    lam2 = damping**2 * (1.0 - (s_min / threshold) ** 2) if s_min < threshold else 0.0
    return (Vt.T * (sigma / (sigma**2 + lam2))) @ U.T


@dataclass(frozen=True)
class ControllerConfig:
    """Everything :class:`WipeController` needs besides the robot model."""

    admittance: AdmittanceGains = AdmittanceGains()
    base: UnicycleGains = UnicycleGains()
    safety: SafetyLimits = SafetyLimits()
    force_ramp: float = 0.6
    """Seconds over which the force setpoint rises to the goal's from where pressing starts: 0 N at
    the contact window's start, or the force felt at a landing before it (``landing_force``)."""
    force_window: float = 2.0
    """Seconds before and after the contact window in which the measured force drives the
    admittance law; outside, the pad is in the air and the reading is ignored (the safety limit
    still watches it)."""
    approach_offset: float = 0.0
    """Height (m) above its planned path at which the pad arrives at the contact window's start;
    the admittance law then lowers it onto the table (0: off)."""
    ik_damping: float = 0.1
    """Largest λ of the damped least-squares steps from pad target to arm joints."""
    ik_singular_threshold: float = 0.1
    """Smallest singular value of the arm Jacobian below which the damping is switched on."""
    ik_iterations: int = 3
    """Gauss-Newton steps per tick (the first is exact to first order in the pad error; later ones
    also re-solve around joints clamped at their limits)."""
    table_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Outward (upward) table normal in the world; the pad presses along its negative."""
    interpolation: str = "cubic"
    """'linear' or 'cubic' (see :class:`TrajectoryReference`)."""
    arm_compensates_base: bool = True
    """Let the arm absorb the base's pose error so the pad stays on its planned path."""
    slow_down_error: tuple[float, float] = (0.03, 0.10)
    """Tool tracking errors (m) between which the trajectory clock slows from real time down to
    ``min_time_scale``, so a lagging robot catches up instead of being aborted."""
    min_time_scale: float = 0.25
    """Slowest rate of the trajectory clock (trajectory seconds per second), > 0."""
    press_hold: float = 1.5
    """Most seconds the trajectory clock stands still where pressing began, while the force builds
    up, so the pad presses before it slides (0: off)."""
    press_force: float = 0.8
    """Share of the force setpoint, measured after the ramp, that ends ``press_hold`` early."""
    press_release: float = 0.4
    """Seconds (node clock) over which the trajectory clock's rate ramps from 0 back up when
    ``press_hold`` ends (the plan slides on at once: a velocity step jolts the pressed pad)."""
    start_blend: float = 0.5
    """Seconds over which the arm's command blends (raised cosine) from where the arm is at the
    goal's first tick into the plan, which starts where the arm was when it was planned."""

    base_smoothing: float = 0.4
    """Width (s) of the centred moving average of the plan that the base tracks (the plan's
    velocity steps at its knots become ramps); the arm still puts the pad on the plan; 0: the plan."""

    base_error_filter: float = 0.05
    """Time constant (s) of the first-order low-pass on the base's pose error that the arm makes
    up for and the base's feedback corrects (0: none; see :meth:`WipeController.step`)."""

    landing_force: float = 3.0
    """Measured normal force (N) at which a pad touching the table before the contact window
    counts as landed (held for ``landing_time``, the plan's pad within ``landing_height``):
    pressing starts there, the setpoint ramping from the force measured then."""
    landing_time: float = 0.03
    """Seconds the force must stay at ``landing_force`` for a landing."""
    landing_height: float = 0.025
    """Height (m) above its depth at the contact window's start within which the plan's deepest
    pad point must be for a landing (tilted plans touched with a corner 17 mm above)."""
    hold_depth: bool = True
    """While pressing, the admittance alone sets the pad's depth along the table normal (hybrid
    force/position control: the plan's normal motion is dropped, its tangent and orientation kept)."""
    level_pad: bool = True
    """Near the contact (within ``force_window``) turn the pad's long (y) axis level with the
    table: the plan's roll is dropped, its pitch (free in eq. 7, §VI) kept."""
    level_fade: float = 0.5
    """Seconds over which ``level_pad`` fades out for the rest of a goal once it drives an arm
    joint to its limit."""
    pad_half_size: tuple[float, float] = (0.025, 0.15)
    """Half extents (m) of the pad's face along the wiper frame's x and y (the 5 x 30 cm pad), whose
    corners give the deepest face point for ``hold_depth``."""

    def __post_init__(self) -> None:
        if (
            self.ik_iterations < 1
            or self.ik_damping < 0
            or self.ik_singular_threshold <= 0
            or self.force_ramp < 0
            or self.force_window < 0
            or self.approach_offset < 0
            or not 0 < self.min_time_scale <= 1
            or self.press_hold < 0
            or self.press_release < 0
            or not 0 <= self.press_force <= 1
            or self.start_blend < 0
            or self.base_smoothing < 0
            or self.base_error_filter < 0
            or self.landing_force <= 0
            or min(self.pad_half_size) < 0
            or self.landing_time < 0
            or self.landing_height < 0
            or self.level_fade < 0
            or not 0 <= self.slow_down_error[0] < self.slow_down_error[1]
        ):
            raise ValueError(
                f"need ik_iterations >= 1, ik_damping >= 0, ik_singular_threshold > 0, force_ramp >= 0, "
                f"force_window, approach_offset, start_blend, base_smoothing, base_error_filter, pad_half_size >= 0, "
                f"landing_force > 0, landing_time, landing_height, level_fade >= 0, press_hold, press_release >= 0, "
                f"0 <= press_force <= 1, 0 < min_time_scale <= 1, 0 <= slow_down_error[0] < [1], got {self}"
            )
        if self.interpolation not in ("linear", "cubic"):
            raise ValueError(f"interpolation must be 'linear' or 'cubic', got {self.interpolation!r}")


@dataclass(frozen=True)
class ControlOutput:
    """One tick's commands and the figures the action feedback reports."""

    u_r: float
    u_psi: float
    q_arm: np.ndarray
    qd_arm: np.ndarray
    tracking_error: float
    force: float
    force_ref: float
    in_contact_phase: bool
    offset: float
    abort: str | None


class WipeController:
    """Tracks one goal: call :meth:`step` every control tick with the measured state and force."""

    def __init__(
        self,
        kinematics: WholeBodyKinematics,
        goal: Goal,
        config: ControllerConfig,
        streams: tuple[str, ...],
        start: float | None = None,
    ):
        """``streams``: the sensor streams the watchdog watches, first heard by ``start`` + timeout."""
        self.kin = kinematics
        self.goal = goal
        self.config = config
        self.reference = TrajectoryReference(goal.times, goal.states, goal.velocities, config.interpolation)
        self.admittance = NormalAdmittance(config.admittance)
        self.safety = SafetyMonitor(config.safety, streams, start)
        self.n_press = -np.asarray(config.table_normal, dtype=float) / np.linalg.norm(config.table_normal)
        # Targets stay a hair inside the limits, so a driver parsing the URDF to other last bits accepts them.
        self.q_lower, self.q_upper = (
            kinematics.position_limits[0][ARM] + 1e-9,
            kinematics.position_limits[1][ARM] - 1e-9,
        )
        self.qd_max = kinematics.velocity_limits[ARM]
        self._start: tuple[float, np.ndarray] | None = None  # (t, arm minus plan) at the first tick
        self._base_error: np.ndarray | None = None  # low-passed base pose error (x, y, yaw)
        hx, hy = config.pad_half_size
        self._corners = np.array([[sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])  # wiper frame
        self._landing: tuple[float, float, float] | None = None  # (t, force, deepest face depth) when pressing began
        self._level_scale, self._level_fading = 1.0, False  # level_pad's share, and whether it is fading out
        self._touching_since: float | None = None  # trajectory time since which the force is at landing_force
        t0 = goal.contact_window[0]
        p0, R0 = kinematics.pose(self.reference.sample(t0)[0])
        self._depth_at_contact = self._deepest(p0, R0)
        self._hold = 0.0  # ``hold_depth``'s correction of the plan along the pressing direction (m)
        self._pressed = 0.0  # seconds (node clock) since pressing began
        self._press_held = False  # whether the trajectory clock stands still for the press (``press_hold``)
        self._released: float | None = None  # seconds (node clock) since press_hold ended

    @property
    def duration(self) -> float:
        return self.reference.duration

    def _deepest(self, p: np.ndarray, R: np.ndarray) -> float:
        """How far (m) the deepest corner of the pad's face at pose (p, R) lies along the pressing
        direction."""
        return float(np.max((p + self._corners @ R.T) @ self.n_press))

    def _level_weight(self, t: float) -> float:
        """How much of the pad's roll ``level_pad`` removes at time ``t``: a smoothstep from 0 to 1
        over the first half of the force window before the contact window (the pad in the air),
        1 over the window, and back to 0 over the half window after it, while the pad lifts: both
        ends then stay above the lower of the plan's ends and the pad's centre. Once pressing has
        started the weight does not grow: turning a pad that presses one corner flat puts the
        admittance's depth on all four (a rolled plan landing early read 26 N)."""
        (t0, t1), half = self.goal.contact_window, 0.5 * self.config.force_window

        def weight(t: float) -> float:
            if half <= 0:
                return 1.0 if t0 <= t <= t1 else 0.0
            u = float(np.clip(min(t - (t0 - 2 * half), (t1 + half) - t) / half, 0.0, 1.0))
            return u * u * (3.0 - 2.0 * u)

        landed = self._landing is not None and t >= self._landing[0]
        return min(weight(t), weight(self._landing[0])) if landed else weight(t)

    def time_scale(self, tracking_error: float) -> float:
        """Rate of the trajectory clock for the last tracking error: 1 up to slow_down_error[0],
        falling linearly to min_time_scale at slow_down_error[1] and beyond."""
        e0, e1 = self.config.slow_down_error
        return float(np.clip(1.0 - (tracking_error - e0) / (e1 - e0), self.config.min_time_scale, 1.0))

    def clock_rate(self, tracking_error: float) -> float:
        """Rate of the trajectory clock for the next tick: 0 while the pad presses before it slides
        (``press_hold``), then ramping up over ``press_release``, times :meth:`time_scale` of the
        last tracking error."""
        if self._press_held:
            return 0.0
        release = self.config.press_release
        ramp = 1.0 if self._released is None or release <= 0 else min(self._released / release, 1.0)
        return ramp * self.time_scale(tracking_error)

    def step(
        self,
        t: float,
        dt: float,
        x: np.ndarray,
        f_n: float,
        now: float,
        t_meas: float | None = None,
        rate: float = 1.0,
    ) -> ControlOutput:
        """One tick at trajectory time ``t`` (s), ``dt`` since the last tick, measured state ``x`` (10,)
        taken at trajectory time ``t_meas`` (default ``t``), measured normal force ``f_n`` (N, positive
        when pressing), ``now`` on the watchdog's clock, ``rate`` the trajectory clock's (it scales
        the plan's velocities fed forward: 0 while the clock stands still).

        Errors compare the measurement with the plan at the measurement's time, so sensor latency
        is not mistaken for tracking error; the base is assumed to have kept its error since then.
        """
        cfg = self.config
        x_ref, xd_ref = self.reference.sample(t)
        xd_ref = xd_ref * rate
        x_ref_meas = x_ref if t_meas is None else self.reference.sample(t_meas)[0]
        b_ref, bd_ref, base_now = self._base_reference(t, dt, x, x_ref, xd_ref, x_ref_meas, t_meas, rate)
        in_contact, feel = self._near(t, 0.0), self._near(t, cfg.force_window)
        p_ref, R_ref, level, depth, plan_depth = self._pad_reference(t, x_ref, feel)
        pressing, f_ref, f_ref_rate = self._pressing(t, dt, f_n, feel, depth, plan_depth)
        hold_before = self._hold_depth(pressing, depth)
        d = self._admittance_offset(t, dt, f_n, f_ref, f_ref_rate, feel, pressing)
        x_cmd = np.concatenate([base_now, x_ref[ARM]]) if cfg.arm_compensates_base else x_ref.copy()
        J, J_pinv, free = self._solve_ik(x_cmd, p_ref + d * self.n_press, R_ref)
        self._fade_levelling(level, free, dt)
        qd_arm = self._arm_velocity(dt, xd_ref, bd_ref, J, J_pinv, hold_before)
        q_arm, qd_arm = self._blend_start(t, x, x_ref, x_cmd, qd_arm)
        u_r, u_psi = unicycle_tracking(base_now, b_ref, bd_ref, cfg.base)
        p_e, _ = self.kin.pose(x)
        p_ref_meas = p_ref if t_meas is None else self.kin.pose(x_ref_meas)[0]
        tracking_error = float(np.linalg.norm(p_e - p_ref_meas))
        abort = self.safety.check(now, f_n, tracking_error, self._near(t, self.safety.limits.contact_margin))
        return ControlOutput(u_r, u_psi, q_arm, qd_arm, tracking_error, float(f_n), f_ref, in_contact, d, abort)

    def _near(self, t: float, margin: float) -> bool:
        """Whether ``t`` is within ``margin`` (s) of a non-empty contact window."""
        t0, t1 = self.goal.contact_window
        return t0 < t1 and t0 - margin <= t <= t1 + margin

    def _base_reference(self, t, dt, x, x_ref, xd_ref, x_ref_meas, t_meas, rate: float):
        """The base's reference pose and rate (the plan's moving average over ``base_smoothing``)
        and where the base is taken to be now: the reference plus its low-passed error
        (``base_error_filter``: matching a 120 Hz state to the plan through quantized stamps
        jitters by ~1 mm, which the arm's compensation amplified into 40-50 N spikes)."""
        cfg = self.config
        if cfg.base_smoothing > 0:
            b_ref, bd_ref = (v[:3] for v in self.reference.sample_averaged(t, cfg.base_smoothing))
            bd_ref = bd_ref * rate
            b_ref_meas = b_ref if t_meas is None else self.reference.sample_averaged(t_meas, cfg.base_smoothing)[0][:3]
        else:
            b_ref, bd_ref, b_ref_meas = x_ref[:3], xd_ref[:3], x_ref_meas[:3]
        base_error = x[:3] - b_ref_meas
        base_error[2] = wrap_angle(base_error[2])
        if self._base_error is None or cfg.base_error_filter <= 0:
            self._base_error = base_error
        else:
            self._base_error = self._base_error + dt / (cfg.base_error_filter + dt) * (base_error - self._base_error)
        return b_ref, bd_ref, b_ref + self._base_error

    def _pad_reference(self, t, x_ref, feel: bool):
        """The pad's reference pose (near the contact its long axis levelled, ``level_pad``), the
        levelling's weight, and the deepest face point's depth of the commanded and of the planned pad."""
        p_ref, R_ref = self.kin.pose(x_ref)
        plan_depth = self._deepest(p_ref, R_ref)  # of the plan itself, for the landing's gate
        level = self._level_weight(t) * self._level_scale if self.config.level_pad and feel else 0.0
        if level > 0:
            R_ref = level_long_axis(R_ref, -self.n_press, level)
        return p_ref, R_ref, level, self._deepest(p_ref, R_ref), plan_depth

    def _pressing(self, t, dt, f_n, feel: bool, depth: float, plan_depth: float):
        """Whether the pad presses, the force setpoint and its rate: pressing starts at the contact
        window or at a landing felt before it (``landing_force`` for ``landing_time``, the plan's
        pad within ``landing_height``), the setpoint ramping over ``force_ramp`` seconds of the
        node's clock from the force measured then (the trajectory clock stands still meanwhile,
        ``press_hold``), and lasts to the window's end."""
        cfg = self.config
        t0, t1 = self.goal.contact_window
        touching = (
            feel and t < t0 and f_n >= cfg.landing_force and plan_depth >= self._depth_at_contact - cfg.landing_height
        )
        if not touching:
            self._touching_since = None
        elif self._touching_since is None:
            self._touching_since = t
        landed = touching and t - self._touching_since >= cfg.landing_time
        started = self._landing is None and t0 < t1 and (t0 <= t <= t1 or landed)
        if started:
            self._landing = (t, float(np.clip(f_n, 0.0, self.goal.force_setpoint)), depth)
        pressing = self._landing is not None and t <= t1
        f_ref, f_ref_rate = 0.0, 0.0
        if pressing:
            self._pressed += 0.0 if started else dt
            f_land, goal_force = self._landing[1], self.goal.force_setpoint
            f_ref = f_land + force_setpoint(self._pressed, (0.0, np.inf), goal_force - f_land, cfg.force_ramp)
            if cfg.force_ramp > 0 and self._pressed < cfg.force_ramp:  # the ramp's rate, fed forward
                f_ref_rate = (goal_force - f_land) / cfg.force_ramp
            pressed = self._pressed >= cfg.force_ramp and f_n >= cfg.press_force * goal_force
            held = self._press_held
            self._press_held = self._pressed < cfg.press_hold and not pressed and (started or held)
        else:
            held, self._press_held = self._press_held, False
        if held and not self._press_held:
            self._released = dt  # the clock runs again from the next tick, its rate ramping up
        elif self._released is not None:
            self._released += dt
        return pressing, f_ref, f_ref_rate

    def _hold_depth(self, pressing: bool, depth: float) -> float:
        """Hybrid force/position (``hold_depth``): while pressing the pad keeps the depth it had at
        the landing and the admittance alone moves it along the normal; when pressing ends the
        admittance offset takes the hold over, so the target does not jump. Returns the hold before."""
        hold_before = self._hold
        if pressing and self.config.hold_depth:
            self._hold = self._landing[2] - depth
        elif self._hold:
            self.admittance.d += self._hold
            self._hold = hold_before = 0.0
        return hold_before

    def _admittance_offset(self, t, dt, f_n, f_ref, f_ref_rate, feel: bool, pressing: bool) -> float:
        """The pad's offset along the pressing direction (m): the admittance's, plus the hold."""
        approaching = feel and t < self.goal.contact_window[0] and not pressing
        d = self.admittance.step(
            f_n if feel else 0.0,
            f_ref,
            dt,
            pressing=pressing,
            rest=-self.config.approach_offset if approaching else 0.0,
            f_ref_rate=f_ref_rate,
        )
        return d + self._hold

    def _solve_ik(self, x_cmd: np.ndarray, target: np.ndarray, R_ref: np.ndarray):
        """Gauss-Newton steps of the arm (in place on ``x_cmd``) at the base's pose,
        Δq_arm = J_arm⁺ [target − p; log(R_ref Rᵀ)]: a base lagging its plan (it cannot move
        sideways, eq. (6)) is absorbed by the arm. A joint a step pushes past its limit stays there
        and the next step solves with the other six (the arm is redundant). Returns the last
        Jacobian, its arm pseudo-inverse (7, 6) and the joints left free."""
        cfg = self.config
        free = np.ones(7, dtype=bool)
        J_pinv = np.zeros((7, 6))
        for _ in range(cfg.ik_iterations):
            p, R, J = self.kin.pose_and_jacobian(x_cmd)
            J_pinv[:] = 0.0
            if not free.any():  # every joint at a limit: nothing left to move
                break
            J_pinv[free] = damped_pinv(J[:, ARM][:, free], cfg.ik_damping, cfg.ik_singular_threshold)
            e = np.concatenate([target - p, pin.log3(R_ref @ R.T)])
            if np.linalg.norm(e) < 1e-9:  # converged (always, at once, when the base is on its plan)
                break
            q = x_cmd[ARM] + J_pinv @ e
            free &= (q > self.q_lower) & (q < self.q_upper)
            x_cmd[ARM] = np.clip(q, self.q_lower, self.q_upper)
        return J, J_pinv, free

    def _fade_levelling(self, level: float, free: np.ndarray, dt: float) -> None:
        """A levelling that drives a joint to its limit asks more than the arm has: it fades out
        over ``level_fade`` for the rest of the goal, so the pad keeps its target."""
        if level > 0 and not free.all():
            self._level_fading = True
        if self._level_fading:
            fade = self.config.level_fade
            self._level_scale = max(0.0, self._level_scale - dt / fade) if fade > 0 else 0.0

    def _arm_velocity(self, dt, xd_ref, bd_ref, J, J_pinv, hold_before: float) -> np.ndarray:
        """The arm's velocity command: the plan's feedforward, plus the rate of making up for the
        base driving its averaged path, q̇ = −J_arm⁺ J_base (ḃ_ref − ẋ_ref,base) (a driver that
        extrapolates a command otherwise holds that part still and jumps at each command), plus
        the hold's rate. The admittance offset goes by position only."""
        qd_arm = xd_ref[ARM].copy()
        if self.config.arm_compensates_base:
            qd_arm -= J_pinv @ (J[:, :3] @ (bd_ref - xd_ref[:3]))
        if dt > 0 and self._hold != hold_before:
            qd_arm += J_pinv[:, :3] @ (self.n_press * (self._hold - hold_before) / dt)
        return qd_arm

    def _blend_start(self, t, x, x_ref, x_cmd, qd_arm):
        """The arm's command with the start's difference from the plan faded out over
        ``start_blend`` (s), clipped to the joint limits (goals may touch a limit within 1e-6), its
        velocity to the URDF's."""
        if self._start is None:
            self._start = (t, x[ARM] - x_ref[ARM])
        t_start, gap = self._start
        blend = self.config.start_blend
        if blend > 0 and t - t_start < blend:
            phase = np.pi * (t - t_start) / blend
            x_cmd[ARM] += gap * 0.5 * (1 + np.cos(phase))
            qd_arm = qd_arm - gap * 0.5 * np.pi / blend * np.sin(phase)
        return np.clip(x_cmd[ARM], self.q_lower, self.q_upper), np.clip(qd_arm, -self.qd_max, self.qd_max)

    def hold(self, x: np.ndarray, lift: float) -> np.ndarray:
        """Arm positions that hold the measured arm still, the pad raised ``lift`` metres along the
        table normal (to unload the pad when stopping in contact)."""
        _, _, J = self.kin.pose_and_jacobian(x)
        J_pinv = damped_pinv(J[:, ARM], self.config.ik_damping, self.config.ik_singular_threshold)
        return np.clip(x[ARM] - lift * (J_pinv[:, :3] @ self.n_press), self.q_lower, self.q_upper)


class ExecutionStats:
    """Running figures of one execution: RMS end-effector tracking error over the whole run, RMS
    normal-force error over the contact phase once the setpoint has ramped up, peak force."""

    def __init__(self) -> None:
        self.ticks: list[float] = []  # wall-clock time of each control tick (s)
        self.latencies: list[float] = []  # age of the joint state each tick used (s, sim clock)
        self.sq_tracking, self.n_tracking = 0.0, 0
        self.sq_force, self.n_force = 0.0, 0
        self.max_force = 0.0

    def add(self, out: ControlOutput, force_setpoint: float) -> None:
        self.sq_tracking += out.tracking_error**2
        self.n_tracking += 1
        self.max_force = max(self.max_force, out.force)
        if out.in_contact_phase and out.force_ref >= force_setpoint:
            self.sq_force += (out.force - out.force_ref) ** 2
            self.n_force += 1

    @property
    def rms_tracking_error(self) -> float:
        return float(np.sqrt(self.sq_tracking / max(self.n_tracking, 1)))

    @property
    def rms_force_error(self) -> float:
        return float(np.sqrt(self.sq_force / max(self.n_force, 1)))

    def loop_summary(self) -> str:
        """The control loop's achieved rate and 99th-percentile period, from :attr:`ticks`."""
        if len(self.ticks) < 3:
            return "control loop: too few ticks to measure"
        periods = np.diff(self.ticks)
        text = f"control loop {1.0 / periods.mean():.0f} Hz, p99 period {np.percentile(periods, 99) * 1e3:.1f} ms"
        if self.latencies:
            age = 1e3 * np.asarray(self.latencies)
            text += f", joint states {np.median(age):.0f} ms old (median), p99 {np.percentile(age, 99):.0f} ms"
        return text
