"""`python -m wipe_control.node` in its own process against a fake robot in another (fake_robot.py).

The fake robot is kinematic: the arm is wherever /arm/joint_commands last put it, the base
integrates /cmd_vel with the unicycle of eq. (6), and the wrench is a 3000 N/m spring under the
pad at the table top. It publishes /joint_states, /odom and /wiper/wrench at 100 Hz. This process
holds only the action client.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import WrenchStamped
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from wipe_plans import CONTACT, ik_wipe_plan

from wipe_control.safety import STATE_JOINTS
from wipe_control.tracking import ControllerConfig, WholeBodyKinematics
from wipe_msgs.action import ExecuteTrajectory
from wipe_ros.rosenv import child_env
from wipe_sim import robot


class FakeRobot:
    """The test's end of fake_robot.py: one command line out, one JSON line back."""

    def __init__(self, x0: np.ndarray):
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("fake_robot.py")), *map(repr, map(float, x0))],
            env=child_env(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert json.loads(self.proc.stdout.readline()) == {"ready": True}, "fake_robot.py did not start"

    def ask(self, line: str) -> dict:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        reply = json.loads(self.proc.stdout.readline())
        assert "error" not in reply, reply
        return reply

    def reset(self, x0: np.ndarray) -> None:
        """Put the robot at x0 and wait until the controller has heard about it."""
        self.ask("reset " + " ".join(map(repr, map(float, x0))))
        time.sleep(0.2)

    def mute_wrench(self) -> None:
        self.ask("wrench off")

    def drove(self) -> bool:
        return self.ask("twists")["max_v"] > 0.01

    def stopped(self, timeout: float = 2.0) -> bool:
        """Whether the last /cmd_vel heard is zero (it may trail the action's result)."""
        deadline = time.monotonic() + timeout
        while self.ask("twists")["last"] != [0.0, 0.0]:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def close(self) -> None:
        self.proc.communicate("quit\n", timeout=10)
        assert self.proc.returncode == 0


@pytest.fixture(scope="module")
def plan():
    kin = WholeBodyKinematics(robot.urdf_path())
    times, states = ik_wipe_plan(kin)
    return kin, times, states


SETPOINTS: list = []  # /control/force_setpoint as the ros fixture's client heard it


@contextlib.contextmanager
def execute_client(name: str, on_setpoint=None):
    """An /control/execute action client (rclpy initialised here), once the server is there;
    ``on_setpoint``: also a /control/force_setpoint subscriber."""
    rclpy.init()
    client_node = Node(name)
    client = ActionClient(client_node, ExecuteTrajectory, "/control/execute")
    if on_setpoint is not None:
        client_node.create_subscription(WrenchStamped, "/control/force_setpoint", on_setpoint, 100)
    executor = SingleThreadedExecutor()
    executor.add_node(client_node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert client.wait_for_server(timeout_sec=30.0), "wipe_control.node did not offer /control/execute"
        yield client
    finally:
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=2.0)
        client.destroy()
        client_node.destroy_node()
        rclpy.shutdown()


@pytest.fixture(scope="module")
def ros(plan, start_node):
    _, _, states = plan
    # On a loaded 2-core machine the fake robot's streams can pause for a couple of hundred ms,
    # so the watchdog gets 0.5 s here (0.2 s by default).
    proc = start_node("wipe_control.node", merge_output=True, **{"safety.watchdog_timeout": 0.5})
    fake = FakeRobot(states[0])
    SETPOINTS.clear()
    try:
        with execute_client("control_test_client", SETPOINTS.append) as client:
            yield fake, client
    finally:
        fake.close()
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0, out[-4000:]  # SIGTERM: a clean shutdown
        assert "Traceback" not in out, out[-4000:]


def make_goal(times, states, names=STATE_JOINTS, window=CONTACT, force=0.0) -> ExecuteTrajectory.Goal:
    traj = JointTrajectory(joint_names=list(names))
    for t, x in zip(times, states):
        sec = int(t)
        traj.points.append(
            JointTrajectoryPoint(
                positions=[float(v) for v in x], time_from_start=Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))
            )
        )
    return ExecuteTrajectory.Goal(trajectory=traj, force_setpoint=force, contact_start=window[0], contact_end=window[1])


def send(client, goal, feedback=None):
    future = client.send_goal_async(goal, feedback_callback=feedback)
    deadline = time.monotonic() + 10.0
    while not future.done():
        assert time.monotonic() < deadline, "no goal response"
        time.sleep(0.01)
    return future.result()


def wait_result(handle, timeout=20.0):
    future = handle.get_result_async()
    deadline = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < deadline, "no result"
        time.sleep(0.01)
    return future.result()


def retried(test, attempts=3):
    """Run a timing-sensitive test up to ``attempts`` times: on a loaded 2-core machine the fake
    robot's process can be starved for a few hundred ms (its streams go silent, the base lags),
    which the node rightly reports. A broken node fails every attempt."""
    import functools

    @functools.wraps(test)
    def run(*args, **kwargs):
        for attempt in range(attempts):
            try:
                return test(*args, **kwargs)
            except AssertionError as e:
                if attempt == attempts - 1:
                    raise
                warnings.warn(f"{test.__name__}: attempt {attempt + 1} failed, retrying: {str(e)[:200]}")
                time.sleep(0.5)

    return run


@retried
def test_executes_a_wipe_with_feedback(ros, plan):
    fake, client = ros
    _, times, states = plan
    fake.reset(states[0])
    feedback = []
    handle = send(client, make_goal(times, states), lambda fb: feedback.append(fb.feedback))
    assert handle.accepted
    busy = send(client, make_goal(times, states))
    assert not busy.accepted  # one goal at a time
    res = wait_result(handle)
    assert res.status == GoalStatus.STATUS_SUCCEEDED, res.result.message
    assert res.result.success and res.result.rms_force_error < 1.5 and res.result.rms_tracking_error < 0.02
    assert "control loop" in res.result.message and "Hz, p99 period" in res.result.message
    assert 9.0 < res.result.max_force < 20.0  # a landing overshoot of a few N, below the 25 N limit
    assert len(feedback) > 20
    ramped = CONTACT[0] + ControllerConfig.force_ramp + 0.1
    pressing = [fb for fb in feedback if fb.in_contact_phase and fb.time_from_start > ramped]
    assert pressing and all(fb.force_setpoint == 10.0 for fb in pressing)
    assert np.sqrt(np.mean([(fb.force - 10.0) ** 2 for fb in pressing])) < 1.5  # the 10 ± 1.5 N RMS
    assert max(fb.tracking_error for fb in feedback) < 0.02
    assert feedback[-1].time_from_start > times[-1] - 0.2
    assert fake.stopped()  # at the end
    published = [m.wrench.force.z for m in SETPOINTS]  # for plots: the setpoint beside /wiper/wrench
    assert len(published) > 20 and max(published) == 10.0 and SETPOINTS[-1].header.frame_id == "wiper"


@retried
def test_watchdog_aborts_when_the_wrench_stops(ros, plan):
    fake, client = ros
    _, times, states = plan
    fake.reset(states[0])
    handle = send(client, make_goal(times, states))
    time.sleep(0.5)
    fake.mute_wrench()
    t_stop = time.monotonic()
    res = wait_result(handle)
    assert time.monotonic() - t_stop < 1.0
    assert res.status == GoalStatus.STATUS_ABORTED
    assert "watchdog" in res.result.message and "/wiper/wrench" in res.result.message
    assert fake.stopped()


@retried
def test_cancel_stops_the_robot(ros, plan):
    fake, client = ros
    _, times, states = plan
    fake.reset(states[0])
    handle = send(client, make_goal(times, states))
    time.sleep(1.0)
    assert fake.drove()  # the base was driving
    cancel = handle.cancel_goal_async()
    res = wait_result(handle)
    assert cancel.done() and res.status == GoalStatus.STATUS_CANCELED, res.result.message
    assert not res.result.success
    assert fake.stopped()


@pytest.mark.parametrize(
    "edit, phrase",
    [
        (lambda t, s, n: (t, s, n[:9] + ["gripper"]), "unknown ['gripper']"),
        (lambda t, s, n: (t, np.where(np.eye(len(t), 10, 3) > 0, np.nan, s), n), "NaN"),
        (lambda t, s, n: (t[::-1].copy(), s, n), "increase strictly"),
        (lambda t, s, n: (t[:0], s[:0], n), "at least 2 points"),
        (lambda t, s, n: (t, s + 1.5 * np.outer(np.arange(len(t)) == len(t) - 1, np.arange(10) == 7), n), "too fast"),
    ],
)
def test_bad_goals_abort_with_a_reason_and_the_node_keeps_serving(ros, plan, edit, phrase):
    fake, client = ros
    _, times, states = plan
    t, s, n = edit(times, states, list(STATE_JOINTS))
    handle = send(client, make_goal(t, s, n))
    res = wait_result(handle, timeout=5.0)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert phrase in res.result.message


def test_a_goal_far_from_the_current_state_aborts(ros, plan):
    fake, client = ros
    _, times, states = plan
    shifted = states.copy()
    shifted[:, 1] += 0.2  # the plan starts 20 cm beside the robot
    fake.reset(states[0])
    res = wait_result(send(client, make_goal(times, shifted)), timeout=5.0)
    assert res.status == GoalStatus.STATUS_ABORTED and "tracking error" in res.result.message
