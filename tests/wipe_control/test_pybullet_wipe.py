"""The controller in-process against the PyBullet world (no ROS): press at 10 N and wipe a line.

Two sources of plans: inverse kinematics (``wipe_plans.ik_wipe_plan``: base driving forward, pad
flat on the planned table top, 0.3 m wipe at the paper's 0.15 m/s), run against tables higher
and lower than planned; and a whole wipe planned by ``wipe_trajopt.planner.plan_wipe`` from the
world's start state. The controller reads the world's joint states and F/T wrench and commands
the unicycle base and the arm every physics step (240 Hz).
"""

from __future__ import annotations

import numpy as np
import pytest
from wipe_plans import CONTACT, WIPE, WIPE_PHASE, Z_TOP, ik_wipe_plan

from wipe_control.safety import STATE_JOINTS, SafetyLimits, validate_goal
from wipe_control.tracking import ControllerConfig, ExecutionStats, WholeBodyKinematics, WipeController
from wipe_sim import robot
from wipe_sim.world import TABLE_POSE, Scene, World


@pytest.fixture(scope="module")
def kin():
    return WholeBodyKinematics(robot.urdf_path())


def run_wipe(kin, table_lift: float = 0.0, limits: SafetyLimits = SafetyLimits(), delay: float = 0.0):
    """Execute the IK plan in a world whose table top is ``table_lift`` above the plan's."""
    times, states = ik_wipe_plan(kin)
    table_pose = (TABLE_POSE[0], TABLE_POSE[1], Z_TOP + table_lift, TABLE_POSE[3])
    scene = Scene(particles=np.zeros((0, 2)), chairs=(), table_pose=table_pose, arm_start=tuple(states[0, 3:]))
    return run_plan(kin, times, states, None, CONTACT, scene, limits, delay=delay)


def run_plan(
    kin,
    times,
    states,
    velocities,
    window,
    scene: Scene,
    limits: SafetyLimits = SafetyLimits(),
    delay: float = 0.0,
    **config,
):
    """Execute a plan in the world of ``scene``, the controller seeing joint states and wrench
    ``delay`` seconds old (the graph's transport and scheduling); returns the per-step log (dict
    of arrays), the stats, the abort reason (or None) and the pad's contact force once stopped."""
    goal = validate_goal(list(STATE_JOINTS), times, states, velocities, window, 10.0, 25.0, kin.position_limits)
    ctrl = WipeController(kin, goal, ControllerConfig(safety=limits, **config), ("sensors",))
    world = World(scene)
    stats, log, abort = ExecutionStats(), [], None
    lag = int(round(delay / world.dt))
    measured = []  # (trajectory time, q, f_n) of the last lag + 1 steps
    t, error = 0.0, 0.0  # the trajectory clock, as the node runs it (it stands still for the press, press_hold)
    try:
        for k in range(2 * int(round(times[-1] / world.dt)) + 1):
            rate = ctrl.clock_rate(error)
            t += world.dt * rate if k else 0.0
            if t > times[-1] + 0.5 * world.dt:
                break
            measured = measured[-lag:] if lag else []
            measured.append((t, world.joint_state()[0], world.wrench()[2]))  # f_n: the pad's push along wiper z
            t_meas, q, f_n = measured[0]
            ctrl.safety.watchdog.feed("sensors", k * world.dt)
            out = ctrl.step(t, world.dt, q, f_n, k * world.dt, t_meas=t_meas, rate=rate)
            if out.abort:
                abort = out.abort
                world.set_base_velocity(0.0, 0.0)
                world.set_arm_targets(ctrl.hold(q, 0.01))
                world.step(120)
                break
            stats.add(out, goal.force_setpoint)
            world.set_base_velocity(out.u_r, out.u_psi)
            world.set_arm_targets(out.q_arm)
            world.step()
            p_pad = world.link_pose(robot.WIPER_LINK)[:3, 3]
            log.append((t, out.tracking_error, f_n, world.contact_normal_force(), out.force_ref, *p_pad))
            error = out.tracking_error
        final_contact = world.contact_normal_force()
    finally:
        world.close()
    cols = ("t", "tracking_error", "f_n", "f_true", "f_ref", "px", "py", "pz")
    return dict(zip(cols, np.array(log).T)), stats, abort, final_contact


@pytest.mark.parametrize("table_lift", [0.0, -0.008, 0.008])
def test_presses_at_10_newton_and_tracks_the_wipe(kin, table_lift):
    """The table where the plan expects it, 8 mm lower (the pad searches down) or 8 mm higher
    (the pad lands early and the admittance gives way)."""
    log, stats, abort, _ = run_wipe(kin, table_lift)
    assert abort is None
    t = log["t"]
    pressing = (t >= CONTACT[0] + 0.5) & (t <= CONTACT[1])  # contact phase after the 0.3 s ramp and landing
    rms = np.sqrt(np.mean((log["f_n"][pressing] - 10.0) ** 2))
    assert rms <= 1.5, f"normal force RMS error {rms:.2f} N"
    assert np.sqrt(np.mean((log["f_true"][pressing] - 10.0) ** 2)) <= 1.5  # the contact itself, not just the sensor
    assert log["tracking_error"].max() <= 0.02
    wiping = (t >= WIPE_PHASE[0]) & (t <= WIPE_PHASE[1])
    travelled = log["px"][wiping].max() - log["px"][wiping].min()
    assert travelled == pytest.approx(WIPE[0], abs=0.01)  # the pad really wiped the 30 cm line
    assert np.all(log["f_true"][wiping] > 5.0)  # and never lost the table
    assert np.all(log["f_true"][t > CONTACT[1] + 0.5] == 0.0)  # then lifted off
    assert stats.max_force < 25.0


@pytest.mark.parametrize("delay", [0.05, 0.1])
def test_presses_at_10_newton_with_late_measurements(kin, delay):
    """Joint states and wrench 50-100 ms old, as when the control node waits for a busy CPU in the
    graph: the admittance still lands without a spike and holds 10 N (with D = 200 N s/m, 50 ms
    made the force loop ring: 3-8 N RMS, peaks of 24-27 N that trip the 25 N limit)."""
    log, stats, abort, _ = run_wipe(kin, delay=delay)
    assert abort is None
    t = log["t"]
    pressing = (t >= CONTACT[0] + 0.5) & (t <= CONTACT[1])
    assert np.sqrt(np.mean((log["f_true"][pressing] - 10.0) ** 2)) <= 1.5
    assert log["f_true"].max() < 15.0


def test_force_limit_aborts_and_unloads_the_pad(kin):
    log, _, abort, final_contact = run_wipe(kin, limits=SafetyLimits(force_limit=8.0))
    assert abort is not None and "exceeds the limit of 8.0 N" in abort
    assert CONTACT[0] < log["t"][-1] < CONTACT[0] + 0.5  # while the force was ramping up
    assert final_contact == 0.0  # the stop raised the pad off the table


# Table frame (x, y, theta, length): 30 cm wipes along the width near mid-depth.
TRAJOPT_WIPES = [(0.3, 0.5, 0.0, 0.3), (0.3, 0.45, 0.0, 0.3), (0.35, 0.55, 0.0, 0.3)]


def first_trajopt_plan():
    """(the first of TRAJOPT_WIPES that wipe_trajopt.plan_wipe solves from the world's start, or
    None; the failures): whether it solves a given wipe is the planner's tests' business."""
    from wipe_trajopt.planner import plan_wipe

    state = np.r_[0.0, 0.0, 0.0, robot.HOME_ARM_Q]
    failures = []
    for wipe in TRAJOPT_WIPES:
        result = plan_wipe(state, wipe, [], TABLE_POSE)
        if result.success:
            return result, failures
        failures.append(f"{wipe}: {result.message}")
    return None, failures


def contact_slice(plan):
    """(times, states, contact window, scene starting the robot there) of a plan's knots from ~2.5 s
    before its contact phase (the pad in the air, its descent starting: a tilted pad may touch
    the table with a corner up to 2 s before the wipe) to ~2 s after it (the pad lifts at 3 cm/s)."""
    times, (c0, c1) = plan.times, plan.contact_window
    k0 = int(np.flatnonzero(times <= c0 - 2.5)[-1])
    k1 = int(np.flatnonzero(times >= c1 + 2.0)[0])
    states = plan.states[k0 : k1 + 1]
    scene = Scene(
        particles=np.zeros((0, 2)), chairs=(), base_start=tuple(states[0, :3]), arm_start=tuple(states[0, 3:])
    )
    return times[k0 : k1 + 1] - times[k0], states, (c0 - times[k0], c1 - times[k0]), scene


@pytest.fixture(scope="module")
def trajopt_plan():
    pytest.importorskip("wipe_trajopt.planner")
    result, failures = first_trajopt_plan()
    if result is None:
        pytest.skip("wipe_trajopt.plan_wipe solved none of the wipes: " + "; ".join(failures))
    return result


def test_presses_and_tracks_a_trajopt_wipe(kin, trajopt_plan):
    """The planner's wipe from about 2.5 s before its contact phase (the robot starts there) to
    about 2 s after it. The transits before and after are left out: the planner's Euler knots there
    are up to a second apart while the base turns and drives at once, a path no unicycle follows
    exactly (an exact arc ends up to 13 cm from the next knot), so whether the arm can absorb the
    base's error there depends on the plan: that is a planner property, not this controller's."""
    times, states, window, scene = contact_slice(trajopt_plan)
    log, stats, abort, _ = run_plan(kin, times, states, None, window, scene)
    assert abort is None
    t = log["t"]
    pressing = (t >= window[0] + ControllerConfig.force_ramp + 0.2) & (t <= window[1])  # landed, ramped up
    assert np.sqrt(np.mean((log["f_n"][pressing] - 10.0) ** 2)) <= 1.5
    assert np.all(log["f_true"][pressing] > 5.0)
    assert log["tracking_error"].max() <= 0.02
    in_window = (t >= window[0]) & (t <= window[1])
    travelled = log["px"][in_window].max() - log["px"][in_window].min()  # the wipe runs along world x
    assert travelled == pytest.approx(0.3, abs=0.03)
    assert stats.max_force < 25.0
    assert np.all(log["f_true"][t > window[1] + 1.8] == 0.0)  # lifted off afterwards
