"""Goal validation, the watchdog and the run-time limits."""

import numpy as np
import pytest

from wipe_control.safety import STATE_JOINTS, GoalError, SafetyLimits, SafetyMonitor, Watchdog, validate_goal

NAMES = list(STATE_JOINTS)
TIMES = np.array([0.0, 1.0, 2.0])
POS = np.arange(30, dtype=float).reshape(3, 10) * 0.01


def check(names=NAMES, times=TIMES, pos=POS, vel=None, window=(0.5, 1.5), f_ref=10.0, limits=None, speeds=None):
    return validate_goal(names, times, pos, vel, window, f_ref, 25.0, limits, speeds)


def test_accepts_a_good_goal_and_reorders_permuted_joints():
    goal = check()
    np.testing.assert_array_equal(goal.states, POS)
    perm = np.random.default_rng(1).permutation(10)
    goal = check(names=[NAMES[i] for i in perm], pos=POS[:, perm], vel=2 * POS[:, perm])
    np.testing.assert_array_equal(goal.states, POS)
    np.testing.assert_array_equal(goal.velocities, 2 * POS)
    assert goal.contact_window == (0.5, 1.5) and goal.force_setpoint == 10.0


@pytest.mark.parametrize(
    "kwargs, phrase",
    [
        ({"names": NAMES[:9]}, "missing ['arm_joint_7']"),
        ({"names": NAMES[:9] + ["gripper"]}, "unknown ['gripper']"),
        ({"names": NAMES[:9] + ["base_x"]}, "duplicates 1"),
        ({"times": TIMES[:1], "pos": POS[:1]}, "at least 2 points"),
        ({"times": np.array([]), "pos": np.zeros((0, 10))}, "at least 2 points"),
        ({"pos": np.where(np.eye(3, 10, 4) > 0, np.nan, POS)}, "NaN"),
        ({"times": np.array([0.0, 1.0, 1.0])}, "increase strictly"),
        ({"times": np.array([0.0, 2.0, 1.0])}, "increase strictly"),
        ({"pos": POS[:, :9]}, "shape"),
        ({"vel": np.zeros((3, 9))}, "velocities"),
        ({"window": (1.5, 0.5)}, "contact window"),
        ({"window": (0.5, 2.5)}, "contact window"),
        ({"window": (np.nan, 1.0)}, "contact window"),
        ({"f_ref": 30.0}, "below the force limit"),
        ({"f_ref": -1.0}, "> 0"),
    ],
)
def test_rejects_bad_goals_with_a_reason(kwargs, phrase):
    with pytest.raises(GoalError) as err:
        check(**kwargs)
    assert phrase in str(err.value)


def test_rejects_a_trajectory_outside_the_joint_limits():
    lower, upper = np.full(10, -np.inf), np.full(10, np.inf)
    upper[5] = 0.1
    with pytest.raises(GoalError, match="arm_joint_3"):
        check(limits=(lower, upper))
    upper[5] = 0.3
    check(limits=(lower, upper))


def test_rejects_velocities_and_knot_jumps_over_the_velocity_limits():
    speeds = np.full(10, 0.5)  # POS moves every joint 0.1 per second
    check(vel=np.full((3, 10), 0.5), speeds=speeds)
    vel = np.full((3, 10), 0.1)
    vel[1, 4] = 1e300
    with pytest.raises(GoalError, match=r"points\[1\]\.velocities of arm_joint_2 is 1e\+300"):
        check(vel=vel, speeds=speeds)
    jump = POS.copy()
    jump[2, 7] += 3.5  # 3.5 rad in one second on arm_joint_5
    with pytest.raises(GoalError, match=r"points\[1\] -> points\[2\] moves arm_joint_5 at 3\.6"):
        check(pos=jump, speeds=speeds)
    check(pos=POS * 5.2, speeds=speeds)  # 0.52 per second: within the 5 % slack of knot differences
    with pytest.raises(GoalError, match="too fast"):
        check(pos=POS * 5.5, speeds=speeds)


def test_watchdog_reports_silent_and_missing_streams():
    wd = Watchdog(0.2, ("a", "b"))
    assert wd.stale(0.0) == ["a (never received)", "b (never received)"]
    wd.feed("a", 1.0)
    wd.feed("b", 1.1)
    assert wd.stale(1.2) == []
    assert wd.stale(1.25) == ["a (silent for 0.250 s)"]
    with pytest.raises(ValueError):
        Watchdog(0.0, ("a",))


def test_monitor_checks_force_tracking_and_watchdog():
    mon = SafetyMonitor(SafetyLimits(force_limit=25.0, watchdog_timeout=0.2, tracking_error_bound=0.05), ("js",))
    mon.watchdog.feed("js", 0.0)
    assert mon.check(0.1, 24.9, 0.049) is None
    assert mon.check(0.1, 40.0, 0.0) is None  # one impact sample: not yet (force_limit_hold)
    assert mon.check(0.11, 10.0, 0.0) is None  # back below: the hold restarts
    assert mon.check(0.12, 26.0, 0.0) is None
    assert "26.0 N exceeds the limit of 25.0 N" in mon.check(0.12 + mon.limits.force_limit_hold, 26.0, 0.0)
    assert "tracking error 0.060 m" in mon.check(0.1, 10.0, 0.06)
    assert "not finite" in mon.check(0.1, np.nan, 0.0)
    assert "watchdog" in mon.check(0.3, 10.0, 0.0)
    with pytest.raises(ValueError):
        SafetyLimits(force_limit=-1.0)


def test_watchdog_gives_streams_never_heard_one_timeout_from_its_start():
    wd = Watchdog(0.2, ("a", "b"), start=1.0)
    assert wd.stale(1.15) == [] and not wd.all_heard()
    wd.feed("a", 1.1)
    assert wd.stale(1.25) == ["b (never received)"]
    wd.feed("b", 1.25)
    assert wd.all_heard() and wd.stale(1.3) == []


def test_monitor_waits_longer_for_a_first_message_than_for_the_next():
    limits = SafetyLimits(watchdog_timeout=0.2, first_message_timeout=2.0)
    mon = SafetyMonitor(limits, ("js",), start=10.0)
    assert mon.check(11.5, 0.0, 0.0) is None  # a fresh node still discovering its publishers
    assert "never received" in mon.check(12.1, 0.0, 0.0)
    mon.watchdog.feed("js", 12.0)
    assert mon.check(12.15, 0.0, 0.0) is None
    assert "silent for 0.250 s" in mon.check(12.25, 0.0, 0.0)
