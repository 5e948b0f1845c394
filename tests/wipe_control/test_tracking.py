"""Trajectory sampling, unicycle base tracking, kinematics and the whole-body controller tick."""

import numpy as np
import pytest

from wipe_control.safety import STATE_JOINTS, SafetyLimits, validate_goal
from wipe_control.tracking import (
    ControllerConfig,
    ExecutionStats,
    TrajectoryReference,
    UnicycleGains,
    WholeBodyKinematics,
    WipeController,
    level_long_axis,
    unicycle_tracking,
    wrap_angle,
)
from wipe_sim.robot import HOME_ARM_Q, urdf_path

ARM_Q = np.array([0.1, 0.7, -0.1, -1.4, 0.1, 1.0, 0.2])  # pad in front of the base, away from singularities


@pytest.fixture(scope="module")
def kin():
    return WholeBodyKinematics(urdf_path())


def test_linear_sampling_is_exact_between_knots():
    times = np.array([0.0, 1.0, 3.0])
    states = np.outer([0.0, 1.0, 2.0], np.ones(10))
    ref = TrajectoryReference(times, states, method="linear")
    x, xd = ref.sample(2.0)
    np.testing.assert_allclose(x, 1.5)
    np.testing.assert_allclose(xd, 0.5)
    x, xd = ref.sample(5.0)  # after the end: hold the last state at rest
    np.testing.assert_allclose(x, 2.0)
    np.testing.assert_allclose(xd, 0.0)
    x, xd = ref.sample(-1.0)
    np.testing.assert_allclose(x, 0.0)
    np.testing.assert_allclose(xd, 0.0)


def test_cubic_uses_given_velocities_and_pchip_never_overshoots():
    times = np.linspace(0.0, 2.0, 5)
    states = np.outer(np.sin(times), np.ones(10))
    vel = np.outer(np.cos(times), np.ones(10))
    ref = TrajectoryReference(times, states, vel)
    for t in (0.5, 0.77, 1.3):
        x, xd = ref.sample(t)
        np.testing.assert_allclose(x, np.sin(t), atol=2e-3)
        np.testing.assert_allclose(xd, np.cos(t), atol=2e-2)
    step = np.outer([0.0, 0.0, 1.0, 1.0], np.ones(10))
    ref = TrajectoryReference(np.arange(4.0), step)
    samples = np.array([ref.sample(t)[0] for t in np.linspace(0, 3, 301)])
    assert samples.min() >= 0.0 and samples.max() <= 1.0
    with pytest.raises(ValueError):
        TrajectoryReference(np.arange(4.0), step, method="quintic")


def test_yaw_across_pi_is_unwrapped():
    states = np.zeros((2, 10))
    states[:, 2] = [3.1, -3.1]
    x, xd = TrajectoryReference(np.array([0.0, 1.0]), states, method="linear").sample(0.5)
    assert abs(wrap_angle(x[2] - np.pi)) < 1e-9
    assert xd[2] == pytest.approx(2 * np.pi - 6.2)


def test_unicycle_feedforward_alone_follows_an_arc_exactly():
    pose_ref = np.array([1.0, 2.0, 0.3])
    v, w = 0.2, 0.4
    rate = np.array([v * np.cos(0.3), v * np.sin(0.3), w])
    assert unicycle_tracking(pose_ref, pose_ref, rate, UnicycleGains()) == pytest.approx((v, w))


def test_unicycle_feedback_converges_onto_a_moving_reference():
    """Closed loop with the unicycle of eq. (6): start 10 cm off and 0.3 rad turned, end on the arc."""
    gains = UnicycleGains()
    dt, v, w = 0.004, 0.15, 0.2

    def reference(t):
        psi_r = w * t
        return np.array([v / w * np.sin(psi_r), v / w * (1 - np.cos(psi_r)), psi_r]), np.array(
            [v * np.cos(psi_r), v * np.sin(psi_r), w]
        )

    pose = np.array([-0.05, 0.1, 0.3])
    steps = int(10.0 / dt)
    for k in range(steps):
        u_r, u_psi = unicycle_tracking(pose, *reference(k * dt), gains)
        pose = pose + dt * np.array([np.cos(pose[2]) * u_r, np.sin(pose[2]) * u_r, u_psi])  # eq. (6)
    pose_ref, _ = reference(steps * dt)
    assert np.linalg.norm(pose[:2] - pose_ref[:2]) < 2e-3
    assert abs(wrap_angle(pose[2] - pose_ref[2])) < 2e-3


def test_unicycle_commands_are_limited():
    gains = UnicycleGains(max_linear=0.3, max_angular=0.5)
    u_r, u_psi = unicycle_tracking(np.zeros(3), np.array([5.0, 0.0, 2.0]), np.zeros(3), gains)
    assert u_r == 0.3 and u_psi == 0.5


def test_jacobian_matches_finite_differences(kin):
    x = np.concatenate([[0.3, -0.2, 0.7], ARM_Q])
    p, R, J = kin.pose_and_jacobian(x)
    eps = 1e-6
    for i in range(10):
        dx = np.zeros(10)
        dx[i] = eps
        p2, R2 = kin.pose(x + dx)
        np.testing.assert_allclose((p2 - p) / eps, J[:3, i], atol=1e-5)
        omega = R2 @ R.T  # small rotation: skew part is the angular velocity · eps
        np.testing.assert_allclose([omega[2, 1], omega[0, 2], omega[1, 0]], J[3:, i] * eps, atol=1e-9)


def test_base_pose_moves_the_pad_rigidly(kin):
    x = np.concatenate([[0.0, 0.0, 0.0], HOME_ARM_Q])
    p0, R0 = kin.pose(x)
    x[:3] = [1.0, -2.0, np.pi / 2]
    p1, R1 = kin.pose(x)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(p1, Rz @ p0 + [1.0, -2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(R1, Rz @ R0, atol=1e-12)


def make_controller(kin, window=(0.0, 2.0), limits=SafetyLimits()):
    times = np.array([0.0, 2.0])
    states = np.tile(np.concatenate([[0.5, 0.1, 0.2], ARM_Q]), (2, 1))
    goal = validate_goal(list(STATE_JOINTS), times, states, None, window, 10.0, 25.0, kin.position_limits)
    return WipeController(kin, goal, ControllerConfig(safety=limits), ("s",)), states[0]


def test_admittance_offset_moves_the_pad_along_the_table_normal_only(kin):
    ctrl, x = make_controller(kin)
    ctrl.safety.watchdog.feed("s", 0.0)
    p_ref, R_ref = kin.pose(x)
    dt = 0.004
    for k in range(200):  # no contact force: the pad descends to look for the table
        out = ctrl.step(k * dt, dt, x, 0.0, 0.0)
    assert out.abort is None and out.in_contact_phase and out.force_ref == 10.0
    assert out.offset > 0.005
    p_cmd, R_cmd = kin.pose(np.concatenate([x[:3], out.q_arm]))
    np.testing.assert_allclose(p_cmd - p_ref, [0.0, 0.0, -out.offset], atol=2e-4)
    np.testing.assert_allclose(R_cmd, level_long_axis(R_ref, np.array([0.0, 0.0, 1.0])), atol=2e-3)  # level_pad
    # Commanded joint velocities are the plan's (here at rest): the offset goes by position only,
    # so a driver extrapolating a late command does not keep pressing.
    assert np.all(out.qd_arm == 0.0)


def test_controller_reports_tracking_error_and_aborts(kin):
    limits = SafetyLimits(tracking_error_bound=0.05, transit_tracking_error_bound=0.1, contact_margin=0.5)
    ctrl, x = make_controller(kin, window=(0.6, 2.0), limits=limits)  # t >= 0.1: near the table already
    ctrl.safety.watchdog.feed("s", 0.0)
    out = ctrl.step(0.1, 0.004, x, 0.0, 0.0)
    assert out.tracking_error == pytest.approx(0.0, abs=1e-9) and out.abort is None
    assert not out.in_contact_phase and out.force_ref == 0.0
    moved = x.copy()
    moved[0] += 0.03
    out = ctrl.step(0.2, 0.004, moved, 0.0, 0.0)
    assert out.tracking_error == pytest.approx(0.03, abs=1e-9) and out.abort is None
    assert out.u_r > 0.0 or out.u_r < 0.0  # the base is driven back
    moved[0] += 0.03
    assert "tracking error" in ctrl.step(0.3, 0.004, moved, 0.0, 0.0).abort
    assert ctrl.step(0.4, 0.004, x, 30.0, 0.0).abort is None  # an impact sample
    assert "exceeds the limit" in ctrl.step(0.44, 0.004, x, 30.0, 0.04).abort  # held 40 ms
    assert "watchdog" in ctrl.step(0.5, 0.004, x, 0.0, 1.0).abort


def test_force_in_the_air_is_ignored_until_near_the_contact_window(kin):
    """A 15 N reading (pad inertia, noise) 2 s before contact leaves the pad where it is; the same
    reading 0.5 s before contact (the table higher than planned) makes the pad give way."""
    times = np.array([0.0, 6.0])
    states = np.tile(np.concatenate([[0.5, 0.1, 0.2], ARM_Q]), (2, 1))
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (3.0, 5.0), 10.0, 25.0, kin.position_limits)
    ctrl = WipeController(kin, goal, ControllerConfig(force_window=1.0), ("s",))
    x = states[0]
    ctrl.safety.watchdog.feed("s", 0.0)
    dt = 0.004
    for t in np.arange(0.5, 1.0, dt):
        out = ctrl.step(t, dt, x, 15.0, 0.0)
    assert out.offset == 0.0 and out.abort is None
    for t in np.arange(2.5, 2.8, dt):
        out = ctrl.step(t, dt, x, 15.0, 0.0)
    assert out.offset < -1e-3  # away from the table


def test_tracking_bound_is_looser_in_transit(kin):
    limits = SafetyLimits(tracking_error_bound=0.05, transit_tracking_error_bound=0.1, contact_margin=0.5)
    ctrl, x = make_controller(kin, window=(1.5, 2.0), limits=limits)
    ctrl.safety.watchdog.feed("s", 0.0)
    moved = x.copy()
    moved[0] += 0.06
    assert ctrl.step(0.1, 0.004, moved, 0.0, 0.0).abort is None  # 6 cm in the air: tolerated
    assert "near the table" in ctrl.step(1.1, 0.004, moved, 0.0, 0.0).abort  # 0.4 s before contact
    moved[0] += 0.06
    assert "in transit" in ctrl.step(0.2, 0.004, moved, 0.0, 0.0).abort


def test_hold_lifts_the_pad(kin):
    ctrl, x = make_controller(kin)
    p0, _ = kin.pose(x)
    p1, _ = kin.pose(np.concatenate([x[:3], ctrl.hold(x, 0.01)]))
    np.testing.assert_allclose(p1 - p0, [0.0, 0.0, 0.01], atol=2e-4)


def test_execution_stats(kin):
    ctrl, x = make_controller(kin)
    stats = ExecutionStats()
    ctrl.safety.watchdog.feed("s", 0.0)
    for t, dt, f in [(0.1, 0.004, 0.0), (1.0, 0.9, 12.0), (1.5, 0.5, 8.0)]:
        stats.add(ctrl.step(t, dt, x, f, 0.0), 10.0)
    assert stats.rms_force_error == pytest.approx(2.0)  # the ramp (t = 0.1) is not counted
    assert stats.max_force == 12.0
    assert stats.rms_tracking_error == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("compensate", [True, False])
def test_arm_absorbs_the_base_pose_error(kin, compensate):
    ctrl, x = make_controller(kin, window=(0.0, 0.0))
    ctrl = WipeController(kin, ctrl.goal, ControllerConfig(arm_compensates_base=compensate), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    p_ref, R_ref = kin.pose(x)
    moved = x.copy()
    moved[:3] += [0.02, -0.02, -0.03]  # the base is off its plan (sideways, which it cannot fix at once)
    out = ctrl.step(0.5, 0.004, moved, 0.0, 0.0)
    p_cmd, R_cmd = kin.pose(np.concatenate([moved[:3], out.q_arm]))
    error = np.linalg.norm(p_cmd - p_ref)
    if compensate:
        assert error < 1e-3 and np.linalg.norm(R_cmd - R_ref) < 1e-3
    else:
        assert error > 0.01  # the pad moves with the base


def test_sensor_latency_is_not_tracking_error(kin):
    """The robot follows a moving plan exactly, but its state arrives 50 ms late."""
    times = np.array([0.0, 4.0])
    states = np.tile(np.concatenate([[0.0, 0.0, 0.0], ARM_Q]), (2, 1))
    states[1, 0] = 0.4  # base driving forward at 0.1 m/s
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (0.0, 0.0), 10.0, 25.0)
    ctrl, fresh = (WipeController(kin, goal, ControllerConfig(interpolation="linear"), ("s",)) for _ in range(2))
    for c in (ctrl, fresh):
        c.safety.watchdog.feed("s", 0.0)
    x_late = ctrl.reference.sample(1.95)[0]
    naive = ctrl.step(2.0, 0.004, x_late, 0.0, 0.0)
    aware = fresh.step(2.0, 0.004, x_late, 0.0, 0.0, t_meas=1.95)  # its own (unfiltered) first tick
    assert naive.tracking_error == pytest.approx(0.005, abs=1e-6)
    assert aware.tracking_error == pytest.approx(0.0, abs=1e-9)
    assert aware.u_r == pytest.approx(0.1, abs=1e-9) and naive.u_r > 0.1  # no spurious catching up
    np.testing.assert_allclose(aware.q_arm, ARM_Q, atol=1e-9)


def test_the_trajectory_clock_slows_while_the_tool_lags(kin):
    ctrl, _ = make_controller(kin)
    assert ctrl.time_scale(0.0) == 1.0 == ctrl.time_scale(0.03)
    assert ctrl.time_scale(0.065) == pytest.approx(0.5)
    assert ctrl.time_scale(0.10) == 0.25 == ctrl.time_scale(1.0)
    with pytest.raises(ValueError):
        ControllerConfig(min_time_scale=0.0)
    with pytest.raises(ValueError):
        ControllerConfig(slow_down_error=(0.1, 0.05))


def test_the_arm_blends_from_where_it_is_into_the_plan(kin):
    """The goal's first posture 0.1 rad off the measured arm (it was still lifting the pad when
    the plan was asked for): the first command is the measured arm, not a jump; after
    ``start_blend`` the command is the plan's (the contact window far off: no admittance offset,
    no levelling)."""
    ctrl, x = make_controller(kin, window=(1.9, 2.0))
    ctrl = WipeController(kin, ctrl.goal, ControllerConfig(force_window=1.0), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    measured = x.copy()
    measured[3:] += 0.1
    first = ctrl.step(0.0, 0.004, measured, 0.0, 0.0)
    np.testing.assert_allclose(first.q_arm, measured[3:], atol=1e-6)
    mid = ctrl.step(0.25, 0.004, measured, 0.0, 0.0)
    assert np.all(mid.qd_arm < 0.0)  # fading the 0.1 rad out
    late = ctrl.step(ctrl.config.start_blend + 0.01, 0.004, measured, 0.0, 0.0)
    np.testing.assert_allclose(late.q_arm, x[3:], atol=1e-6)


def test_the_moving_average_turns_a_velocity_step_into_a_centred_ramp():
    """The plan's base speed steps from 0 to 0.3 m/s at t = 1 s (its controls are held between
    knots): the average over w = 0.4 s ramps the speed over [0.8, 1.2] s at 0.3 / w, strays at most
    Δv w / 8 from the plan, and is the plan wherever the plan is linear for w / 2 around."""
    times = np.array([0.0, 1.0, 3.0])
    states = np.zeros((3, 10))
    states[2, 0] = 0.6
    ref = TrajectoryReference(times, states, method="linear")
    w = 0.4
    for t, speed in [(0.7, 0.0), (0.8, 0.0), (0.9, 0.075), (1.0, 0.15), (1.1, 0.225), (1.2, 0.3), (2.0, 0.3)]:
        x, xd = ref.sample_averaged(t, w)
        assert xd[0] == pytest.approx(speed, abs=1e-9), t
        assert abs(x[0] - ref.sample(t)[0][0]) <= 0.3 * w / 8 + 1e-9
    assert ref.sample_averaged(2.0, w)[0][0] == pytest.approx(0.3, abs=1e-9)
    assert ref.sample_averaged(1.0, w)[0][0] == pytest.approx(0.3 * w / 8, abs=1e-9)
    x_end, xd_end = ref.sample_averaged(3.3, w)  # past the end: the last state held, at rest
    assert x_end[0] == pytest.approx(0.6) and xd_end[0] == 0.0
    np.testing.assert_array_equal(ref.sample_averaged(1.0, 0.0)[0], ref.sample(1.0)[0])


def test_the_base_anticipates_a_speed_step_and_the_pad_stays_on_the_plan(kin):
    """With base_smoothing the base's feedforward starts its ramp w / 2 before the plan's speed
    step (a real base cannot take the step; tracking it lagged 12 cm in transit), while the arm,
    given where the base is, still puts the pad on the plan's pad pose."""
    times = np.array([0.0, 1.0, 3.0])
    states = np.tile(np.concatenate([[0.0, 0.0, 0.0], ARM_Q]), (3, 1))
    states[2, 0] = 0.6
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (0.0, 0.0), 10.0, 25.0)
    smooth = WipeController(kin, goal, ControllerConfig(interpolation="linear", base_smoothing=0.4), ("s",))
    plain = WipeController(kin, goal, ControllerConfig(interpolation="linear", base_smoothing=0.0), ("s",))
    for c in (smooth, plain):
        c.safety.watchdog.feed("s", 0.0)
        c._start = (0.0, np.zeros(7))  # no start blend: the arm on its plan
    t = 0.9
    x_base = smooth.reference.sample_averaged(t, 0.4)[0][:3]  # the base on its averaged path
    x = np.concatenate([x_base, ARM_Q])
    out = smooth.step(t, 0.004, x, 0.0, 0.0)
    assert out.u_r == pytest.approx(0.075, abs=1e-6)  # already ramping up
    assert plain.step(t, 0.004, states[0], 0.0, 0.0).u_r == pytest.approx(0.0, abs=1e-9)
    p_cmd, R_cmd = kin.pose(np.concatenate([x_base, out.q_arm]))
    p_plan, R_plan = kin.pose(smooth.reference.sample(t)[0])
    assert np.linalg.norm(p_cmd - p_plan) < 1e-4 and np.linalg.norm(R_cmd - R_plan) < 1e-4
    # ... and the arm's velocity feedforward cancels the base's: the pad stands still, as planned
    # before the step (a driver extrapolating the command between ticks keeps it on the plan).
    _, _, J = kin.pose_and_jacobian(np.concatenate([x_base, out.q_arm]))
    base_rate = smooth.reference.sample_averaged(t, 0.4)[1][:3]
    assert np.linalg.norm(J[:, :3] @ base_rate) > 0.05  # the base alone would move the pad
    assert np.linalg.norm(J[:, :3] @ base_rate + J[:, 3:] @ out.qd_arm) < 2e-3
    with pytest.raises(ValueError):
        ControllerConfig(base_smoothing=-0.1)


def test_the_base_error_is_low_passed_before_the_arm_makes_up_for_it(kin):
    """A base pose jittering by ±1 mm and ±1 mrad from tick to tick (a 120 Hz state matched to the
    plan through quantized stamps) barely moves the arm's command, while a steady offset is still
    made up for in full: without the filter the jitter went straight into the command (10-18 mrad
    steps near a stretched elbow, 40-50 N on the pad in the graph)."""
    ctrl0, x = make_controller(kin, window=(0.0, 0.0))
    spread = {}
    for tau in (0.0, 0.05):
        ctrl = WipeController(kin, ctrl0.goal, ControllerConfig(base_error_filter=tau, start_blend=0.0), ("s",))
        ctrl.safety.watchdog.feed("s", 0.0)
        cmds = []
        for k in range(250):
            jitter = x.copy()
            jitter[1:3] += 1e-3 if k % 2 else -1e-3
            cmds.append(ctrl.step(0.5 + 0.004 * k, 0.004, jitter, 0.0, 0.0).q_arm)
        spread[tau] = np.ptp(np.array(cmds[-50:]), axis=0).max()
        moved = x.copy()
        moved[:3] += [0.02, -0.01, 0.01]
        for k in range(250):  # 1 s = 20 time constants at a steady offset
            out = ctrl.step(1.5 + 0.004 * k, 0.004, moved, 0.0, 0.0)
        p_cmd, _ = kin.pose(np.concatenate([moved[:3], out.q_arm]))
        assert np.linalg.norm(p_cmd - kin.pose(x)[0]) < 1e-4
    assert spread[0.05] < 0.1 * spread[0.0], spread
    with pytest.raises(ValueError):
        ControllerConfig(base_error_filter=-0.01)


def test_a_landing_felt_before_the_window_starts_pressing_there(kin):
    """The pad meets the table 0.5 s before the planned contact (a higher table, a tilted pad's
    edge): once the force has held for ``landing_time``, pressing starts and the setpoint ramps
    from the force felt there. A single spike (the pad's inertia, a knock) is no landing."""
    times = np.array([0.0, 6.0])
    states = np.tile(np.concatenate([[0.5, 0.1, 0.2], ARM_Q]), (2, 1))
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (3.0, 5.0), 10.0, 25.0, kin.position_limits)
    cfg = ControllerConfig(force_window=1.0, force_ramp=0.3, landing_force=3.0, landing_time=0.03)
    ctrl = WipeController(kin, goal, cfg, ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    dt = 0.004
    for t in np.arange(2.0, 2.5, dt):  # in the force window, below the landing force: not yet
        assert ctrl.step(t, dt, states[0], 2.0, 0.0).force_ref == 0.0
    assert ctrl.step(2.5, dt, states[0], 12.0, 0.0).force_ref == 0.0  # a spike
    assert ctrl.step(2.504, dt, states[0], 0.5, 0.0).force_ref == 0.0
    t, out = 2.508, None
    while out is None or out.force_ref == 0.0:
        out = ctrl.step(t, dt, states[0], 4.0, 0.0)
        t += dt
    t_land = t - dt
    assert t_land - 2.508 == pytest.approx(0.03, abs=dt + 1e-9) and not out.in_contact_phase
    assert out.force_ref == pytest.approx(4.0)
    # the ramp runs on the node's clock (dt), while the trajectory clock stands still (press_hold)
    assert ctrl.step(t_land, 0.15, states[0], 4.0, 0.0).force_ref == pytest.approx(7.0)  # half-way up the ramp
    assert ctrl.clock_rate(0.0) == 0.0
    assert ctrl.step(t_land, 0.16, states[0], 4.0, 0.0).force_ref == pytest.approx(10.0)
    assert ctrl.step(5.1, dt, states[0], 0.0, 0.0).force_ref == 0.0  # the window's end still ends it


def test_no_landing_while_the_plan_holds_the_pad_high(kin):
    """A force felt while the plan's pad is still more than ``landing_height`` above where it will
    press is no landing: pressing there would hold the pad in the air."""
    high = ARM_Q + np.r_[0.0, -0.15, 0.0, 0.0, 0.0, 0.0, 0.0]  # the pad a few cm higher
    states = np.vstack([np.r_[0.5, 0.1, 0.2, high], np.r_[0.5, 0.1, 0.2, ARM_Q], np.r_[0.5, 0.1, 0.2, ARM_Q]])
    assert kin.pose(states[0])[0][2] - kin.pose(states[1])[0][2] > 0.04
    goal = validate_goal(
        list(STATE_JOINTS), np.array([0.0, 3.0, 6.0]), states, None, (3.0, 5.0), 10.0, 25.0, kin.position_limits
    )
    ctrl = WipeController(kin, goal, ControllerConfig(force_window=2.0, interpolation="linear"), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    dt = 0.004
    for t in np.arange(1.2, 1.4, dt):  # 4 cm up: a steady 6 N is not the table
        assert ctrl.step(t, dt, states[0], 6.0, 0.0).force_ref == 0.0
    for t in np.arange(2.8, 2.9, dt):  # < 1 cm up: it is
        out = ctrl.step(t, dt, states[0], 6.0, 0.0)
    assert out.force_ref > 6.0


def test_pressing_holds_the_pad_depth_and_releases_without_a_jump(kin):
    """A plan whose pad moves along the table normal while pressing (its descent continuing, its
    height rippling): the commanded pad keeps the depth of the landing (the admittance in
    equilibrium adds nothing) and follows the plan along the table; when pressing ends, the
    offset takes the hold over, so the command does not jump."""
    times = np.array([0.0, 2.0])
    lower = ARM_Q + np.r_[0.0, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0]
    states = np.vstack([np.r_[0.5, 0.1, 0.2, ARM_Q], np.r_[0.5, 0.1, 0.2, lower]])
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (0.0, 1.0), 10.0, 25.0, kin.position_limits)
    cfg = ControllerConfig(force_ramp=0.0, start_blend=0.0, interpolation="linear")
    ctrl = WipeController(kin, goal, cfg, ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    corners = np.array([[sx * 0.025, sy * 0.15, 0.0] for sx in (-1, 1) for sy in (-1, 1)])

    def deepest(x):  # lowest point of the pad's face (m)
        p, R = kin.pose(x)
        return float(np.min((p + corners @ R.T)[:, 2]))

    dt, x = 0.004, states[0]
    out = ctrl.step(0.0, dt, x, 10.0, 0.0)
    z_land = deepest(np.r_[x[:3], out.q_arm])
    for t in np.arange(dt, 1.0, dt):
        out = ctrl.step(t, dt, x, 10.0, 0.0)  # 10 N: the admittance stays in equilibrium
    x_ref = ctrl.reference.sample(1.0 - dt)[0]
    assert deepest(x_ref) < z_land - 0.005  # the plan went on down
    cmd = np.r_[x[:3], out.q_arm]
    assert deepest(cmd) == pytest.approx(z_land, abs=3e-4)  # the command did not
    np.testing.assert_allclose(kin.pose(cmd)[0][:2], kin.pose(x_ref)[0][:2], atol=1e-3)  # along the table: the plan
    # The velocity feedforward cancels the plan's normal motion too (a driver extrapolates it).
    h, (x_mid, xd_mid) = 1e-3, ctrl.reference.sample(0.5)
    plan_rate = (deepest(x_mid + h * xd_mid) - deepest(x_mid)) / h
    cmd_rate = (deepest(np.r_[x[:3], out.q_arm + h * out.qd_arm]) - deepest(cmd)) / h
    assert abs(cmd_rate) < 0.15 * abs(plan_rate)
    after = ctrl.step(1.0 + dt, dt, x, 0.0, 0.0)
    jump = kin.pose(np.r_[x[:3], after.q_arm])[0] - kin.pose(cmd)[0]
    assert np.linalg.norm(jump) < 1e-3


def test_levelling_the_long_axis_drops_roll_and_keeps_pitch():
    up = np.array([0.0, 0.0, 1.0])
    flat = np.diag([1.0, -1.0, -1.0])  # pad face down, x along the wipe

    def tilted(pitch, roll):  # about the pad's own y (pitch), then its own x (roll)
        cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
        return (
            flat @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        )

    pitched = tilted(0.1, 0.0)
    np.testing.assert_allclose(level_long_axis(pitched, up), pitched, atol=1e-12)  # pitch alone: untouched
    R = tilted(0.1, 0.05)
    L = level_long_axis(R, up)
    np.testing.assert_allclose(L @ L.T, np.eye(3), atol=1e-12)
    assert abs(L[:, 1] @ up) < 1e-12  # the 30 cm side is level
    assert L[2, 0] == pytest.approx(pitched[2, 0], abs=1e-3)  # the pitch stays
    turned = np.arccos(np.clip((np.trace(L @ R.T) - 1) / 2, -1, 1))
    assert turned == pytest.approx(0.05, rel=0.05)  # by the roll, no more (the smallest rotation)
    half = level_long_axis(R, up, 0.5)
    assert np.arcsin(half[:, 1] @ up) == pytest.approx(0.5 * np.arcsin(R[:, 1] @ up), rel=1e-6)
    np.testing.assert_allclose(level_long_axis(R, up, 0.0), R)


def test_the_pad_is_levelled_near_the_contact_only(kin):
    """A plan with 6.6° of roll: the commanded pad keeps it in transit and is level (pitch kept)
    over the contact window."""
    q = ARM_Q + np.r_[0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0]
    states = np.tile(np.r_[0.5, 0.1, 0.2, q], (2, 1))
    goal = validate_goal(
        list(STATE_JOINTS), np.array([0.0, 8.0]), states, None, (4.0, 6.0), 10.0, 25.0, kin.position_limits
    )
    ctrl = WipeController(kin, goal, ControllerConfig(force_window=1.0, start_blend=0.0), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    _, R_plan = kin.pose(states[0])
    assert abs(R_plan[2, 1]) > np.sin(np.deg2rad(5.0))
    dt = 0.004
    out = ctrl.step(1.0, dt, states[0], 10.0, 0.0)
    np.testing.assert_allclose(kin.pose(np.r_[states[0, :3], out.q_arm])[1], R_plan, atol=1e-6)
    out = ctrl.step(5.0, dt, states[0], 10.0, 0.0)
    _, R_cmd = kin.pose(np.r_[states[0, :3], out.q_arm])
    assert abs(R_cmd[2, 1]) < 2e-3  # level along its 30 cm side
    assert R_cmd[2, 0] == pytest.approx(R_plan[2, 0], abs=0.01)  # the pitch of the plan
    # Landed early (0.9 s before the window): the levelling goes no further while
    # pressing, so a pad pressing one corner is not turned flat onto all four.
    ctrl = WipeController(kin, goal, ControllerConfig(force_window=1.0, start_blend=0.0), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    for t in np.arange(3.1, 3.15, dt):  # the force held for landing_time
        ctrl.step(t, dt, states[0], 10.0, 0.0)
    out = ctrl.step(5.0, dt, states[0], 10.0, 0.0)
    _, R_cmd = kin.pose(np.r_[states[0, :3], out.q_arm])
    # landed 0.03 s after the touch at 3.1 s, the levelling's smoothstep then at 17-18 %
    assert 0.80 < np.arcsin(R_cmd[2, 1]) / np.arcsin(R_plan[2, 1]) < 0.85


def test_the_levelling_fades_out_when_it_drives_a_joint_to_its_limit(kin):
    """Every arm joint of a rolled plan at its limit on one side (plans run joints 1 and 3 at
    theirs): levelling would push some past it, so it fades out over ``level_fade`` and the
    command returns to the plan, the pad on its target, instead of clamping off it."""
    q = ARM_Q + np.r_[0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0]
    states = np.tile(np.r_[0.5, 0.1, 0.2, q], (2, 1))
    goal = validate_goal(
        list(STATE_JOINTS), np.array([0.0, 8.0]), states, None, (4.0, 6.0), 10.0, 25.0, kin.position_limits
    )
    cfg = ControllerConfig(force_window=1.0, start_blend=0.0, level_fade=0.5, hold_depth=False)  # the fade alone
    ctrl = WipeController(kin, goal, cfg, ("s",))
    ctrl.q_lower = q - 1e-9  # the plan sits at the (lower) limits; the levelling needs room below
    ctrl.safety.watchdog.feed("s", 0.0)
    dt = 0.004
    out = ctrl.step(4.0, dt, states[0], 10.0, 0.0)
    assert np.any(out.q_arm <= ctrl.q_lower + 1e-12)  # levelling at full weight: clamped
    for t in np.arange(4.0 + dt, 4.6, dt):
        out = ctrl.step(t, dt, states[0], 10.0, 0.0)
    np.testing.assert_allclose(out.q_arm, q, atol=1e-5)  # faded out: the plan's posture
    _, R_plan = kin.pose(states[0])
    np.testing.assert_allclose(kin.pose(np.r_[states[0, :3], out.q_arm])[1], R_plan, atol=1e-5)


def test_arm_velocity_commands_stay_within_the_urdf_limits(kin):
    """A plan that turns joint 1 by 1 rad in 0.2 s (5 rad/s, its URDF limit 1.48 rad/s): the
    commanded velocity is clipped to the limit (a driver refuses or clamps anything beyond)."""
    times = np.array([0.0, 0.2, 2.0])
    states = np.tile(np.concatenate([[0.5, 0.1, 0.2], ARM_Q]), (3, 1))
    states[1:, 3] += 1.0
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (1.9, 2.0), 10.0, 25.0, kin.position_limits)
    ctrl = WipeController(kin, goal, ControllerConfig(interpolation="linear", start_blend=0.0), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    out = ctrl.step(0.1, 0.004, states[0], 0.0, 0.0)
    limit = kin.velocity_limits[3:]
    assert np.all(np.abs(out.qd_arm) <= limit + 1e-12)
    assert out.qd_arm[0] == pytest.approx(limit[0])  # the plan's 5 rad/s, clipped


@pytest.mark.parametrize("force, released_after", [(9.0, 0.6), (2.0, 1.5)])
def test_the_clock_stands_still_while_the_pad_presses_then_ramps_up(kin, force, released_after):
    """At the contact window's start the trajectory clock stands still (``clock_rate`` 0, the plan's
    velocities not fed forward) until the force reads press_force of the setpoint after the ramp
    (9 N: at the ramp's end, 0.6 s), or press_hold has passed (2 N: the table not felt, 1.5 s);
    then its rate ramps up to 1 over press_release (0.4 s), no step of the plan's velocity."""
    times = np.array([0.0, 6.0])
    states = np.vstack([np.r_[0.5, 0.1, 0.2, ARM_Q], np.r_[1.1, 0.1, 0.2, ARM_Q]])  # the base drives 0.1 m/s
    goal = validate_goal(list(STATE_JOINTS), times, states, None, (3.0, 5.0), 10.0, 25.0, kin.position_limits)
    cfg = ControllerConfig(force_ramp=0.6, press_hold=1.5, press_force=0.8, press_release=0.4)
    ctrl = WipeController(kin, goal, cfg, ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    dt, x = 0.004, np.r_[0.8, 0.1, 0.2, ARM_Q]  # where the plan is at the window's start
    assert ctrl.clock_rate(0.0) == 1.0
    ctrl.step(2.996, dt, x, 0.0, 0.0)
    assert ctrl.clock_rate(0.0) == 1.0  # before the window: the clock runs
    ctrl.step(3.0, dt, x, 0.0, 0.0)  # pressing begins
    held, t = 0.0, 3.0
    while True:
        rate = ctrl.clock_rate(0.0)
        out = ctrl.step(t, dt, x, force, 0.0, rate=rate)  # the clock stands at the window's start
        if rate > 0.0:
            break
        assert abs(out.u_r) < 0.01  # the plan's 0.1 m/s not fed forward
        held += dt
        assert held < 2.0
    assert held == pytest.approx(released_after, abs=2 * dt)
    rates, ramp = [rate], 0.0
    while rates[-1] < 1.0:
        t += rates[-1] * dt
        ctrl.step(t, dt, x, force, 0.0, rate=rates[-1])
        rates.append(ctrl.clock_rate(0.0))
        ramp += dt
        assert ramp < 1.0
    assert ramp == pytest.approx(0.4, abs=3 * dt) and np.max(np.diff(rates)) <= 2 * dt / 0.4 + 1e-9  # no step
    assert ctrl.clock_rate(0.0) == 1.0 and ctrl.step(3.1, dt, x, force, 0.0).force_ref == 10.0
