"""The executive in its own process against fake perception, planner, optimizer and controller in
the test process: the observe -> plan -> optimize -> execute loop, its stopping rule, and its
errors (unknown task, a failing planner), after which it keeps serving."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient, ActionServer  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from wipe_msgs.action import ExecuteTrajectory, WipeTable  # noqa: E402
from wipe_msgs.msg import WipeAction  # noqa: E402
from wipe_msgs.srv import PlanTrajectory, PlanWipe  # noqa: E402
from wipe_planner import mission  # noqa: E402
from wipe_planner.loop import Wipe  # noqa: E402
from wipe_ros2cli import rosenv  # noqa: E402


class FakeWorld:
    """A table whose dirt is a row of spill blobs; each executed wipe erases the blob it was aimed at."""

    def __init__(self, node, blobs: int):
        self.node = node
        self.mask = np.zeros((64, 64), np.uint8)
        for k in range(blobs):
            self.mask[10 + 15 * k : 14 + 15 * k, 20:30] = 255
        self.fail_planner = False
        self.abort_executions = 0  # the controller stops this many of the next executions
        self.refuse_policy_wipes = False  # the optimizer refuses the fake policy's wipes (theta 0)
        self.executed: list[WipeAction] = []
        self.pending: WipeAction | None = None
        self.pub = node.create_publisher(Image, "/perception/dirt_mask", 1)
        node.create_timer(0.05, self.publish)
        node.create_service(PlanWipe, "/planner/plan_wipe", self.plan)
        node.create_service(PlanTrajectory, "/trajopt/plan", self.optimize)
        self.map_clears = 0
        node.create_service(Trigger, "/perception/clear_map", self.clear_map)
        self.server = ActionServer(node, ExecuteTrajectory, "/control/execute", self.execute)

    def publish(self):
        msg = Image(height=64, width=64, encoding="mono8", step=64, data=self.mask.tobytes())
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = "table"
        self.pub.publish(msg)

    def clear_map(self, req, resp):
        self.map_clears += 1
        resp.success = True
        return resp

    def plan(self, req, resp):
        if self.fail_planner:
            resp.success, resp.message = False, "policy exploded"
            return resp
        rows, cols = np.nonzero(np.frombuffer(bytes(req.mask.data), np.uint8).reshape(64, 64))
        resp.success = True
        resp.wipe = WipeAction(x=float(cols.min()) / 64, y=float(rows.min()) / 64, theta=0.0, length=0.2)
        return resp

    def optimize(self, req, resp):
        w = req.wipe
        end_x = w.x + w.length * np.cos(w.theta)
        if w.length > 0.15 or end_x > 0.47 or (self.refuse_policy_wipes and w.theta == 0.0):  # out of reach
            resp.success, resp.message = False, "infeasible: out of reach"
            return resp
        self.pending = req.wipe
        traj = JointTrajectory(joint_names=["base_x"])
        traj.points = [JointTrajectoryPoint(positions=[0.0])]
        resp.success, resp.trajectory, resp.contact_start, resp.contact_end = True, traj, 0.1, 0.2
        return resp

    def execute(self, goal_handle):
        assert goal_handle.request.force_setpoint == pytest.approx(10.0)
        wipe = self.pending
        if self.abort_executions > 0:
            self.abort_executions -= 1
            self.executed.append(None)
            goal_handle.abort()
            return ExecuteTrajectory.Result(success=False, message="normal force 31.0 N exceeds the limit of 25.0 N")
        r, c = int(round(wipe.y * 64)), int(round(wipe.x * 64))
        self.mask[max(r - 1, 0) : r + 6, max(c - 1, 0) : c + 12] = 0
        self.executed.append(wipe)
        goal_handle.succeed()
        return ExecuteTrajectory.Result(success=True, message="ok")


@pytest.fixture(scope="module")
def graph():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wipe_planner.executive",
            "--ros-args",
            "-p",
            "use_sim_time:=false",
            "-p",
            "settle_time:=0.1",
            "-p",
            "plan_timeout:=5.0",
        ],
        env=rosenv.child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("fake_world")
    world = FakeWorld(node, blobs=3)
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    client = ActionClient(node, WipeTable, "/wipe_table")
    assert client.wait_for_server(timeout_sec=30.0), "executive did not come up"
    yield world, client
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    assert "Traceback" not in out, out


def send(client, task, max_wipes=10, timeout=60.0):
    feedback = []
    future = client.send_goal_async(
        WipeTable.Goal(task=task, max_wipes=max_wipes), feedback_callback=lambda fb: feedback.append(fb.feedback)
    )
    deadline = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    result_future = future.result().get_result_async()
    while not result_future.done():
        assert time.monotonic() < deadline, "no result in time"
        time.sleep(0.01)
    return result_future.result().result, feedback


def test_unknown_task_is_refused_with_a_message(graph):
    _, client = graph
    result, _ = send(client, "windows")
    assert not result.success and "unknown task" in result.message


def test_planner_failure_aborts_with_its_reason(graph):
    world, client = graph
    world.fail_planner = True
    try:
        result, _ = send(client, "spills")
    finally:
        world.fail_planner = False
    assert not result.success and "policy exploded" in result.message
    assert world.executed == []


def test_wipes_until_clean(graph):
    world, client = graph
    clears = world.map_clears
    result, feedback = send(client, "spills", max_wipes=10)
    assert result.success, result.message
    assert world.map_clears == clears + 1  # perception's memory of earlier dirt was cleared first
    assert result.wipes_used == 3 == len(world.executed)
    # shortened once each: the last 60 % ends out of reach (x > 0.47 m), the first 60 % runs
    assert [w.length for w in world.executed] == pytest.approx([0.2 * 0.6] * 3)
    assert result.final_dirty_pixels == 0
    stages = [f.stage for f in feedback]
    assert stages[:4] == ["observe", "plan", "optimize", "execute"]
    assert stages.count("execute") == 3
    remaining = [f.dirt_remaining for f in feedback if f.stage == "observe"]
    assert remaining == sorted(remaining, reverse=True) and remaining[-1] == 0


def test_a_stopped_wipe_is_counted_and_the_loop_goes_on(graph):
    world, client = graph
    world.executed.clear()
    world.mask[:] = 0
    world.mask[10:14, 20:30] = 255
    world.abort_executions = 1
    result, feedback = send(client, "spills", max_wipes=10)
    assert result.success, result.message
    assert result.wipes_used == 2 and world.executed[0] is None and world.executed[1] is not None
    assert "1 failed along the way" in result.message and "31.0 N exceeds" in result.message


def test_wipes_failing_in_a_row_abort_the_goal(graph):
    world, client = graph
    world.executed.clear()
    world.mask[10:14, 20:30] = 255
    world.abort_executions = 10
    try:
        result, _ = send(client, "spills", max_wipes=10)
    finally:
        world.abort_executions = 0
    assert not result.success and "3 wipes failed in a row" in result.message
    assert result.wipes_used == 3 == len(world.executed)


def test_a_refused_policy_wipe_falls_back_to_the_greedy_heuristic(graph):
    from wipe_sim.baselines import GreedyBaseline
    from wipe_sim.sde import SDEParams

    world, client = graph
    world.executed.clear()
    world.mask[:] = 0
    world.mask[10:14, 20:30] = 255
    expected = GreedyBaseline(SDEParams.spills()).act(world.mask.copy())
    world.refuse_policy_wipes = True
    try:
        result, _ = send(client, "spills", max_wipes=1)
    finally:
        world.refuse_policy_wipes = False
    assert result.wipes_used == 1, result.message
    (wipe,) = world.executed
    assert wipe.theta == pytest.approx(expected[2], abs=1e-6)
    assert wipe.length == pytest.approx(0.35 * expected[3], abs=1e-6)  # the optimizer's length limit, shortened
    full = Wipe(*expected).ends()
    part = Wipe(wipe.x, wipe.y, wipe.theta, wipe.length).ends()
    assert min(np.linalg.norm(part[k] - full[k]) for k in (0, 1)) < 1e-6  # its first or its last part


def test_clean_criterion():
    crit = mission.CleanCriterion(crumbs_done_error=0.02)
    mask = np.zeros((64, 64), np.uint8)
    mask[30:34, 30:34] = 255  # a pile at the centre
    assert crit.done("crumbs", mask, (1.0, 1.0)) and not crit.done("spills", mask, (1.0, 1.0))
    assert mission.crumbs_error(mask, (1.0, 1.0)) < 1e-3
    mask[0:4, 0:4] = 255  # as many crumbs in a corner: half the pixels 0.66 m from the centre
    assert mission.crumbs_error(mask, (1.0, 1.0)) == pytest.approx(0.5 * 2 * (0.5 - 2 / 64) ** 2, rel=0.05)
    assert not crit.done("crumbs", mask, (1.0, 1.0))
