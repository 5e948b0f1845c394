"""Fakes of the executive's peers for its tests: perception's mask and obstacles, the joint states,
the planner, the optimizer and (optionally) the controller, in the test process."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.action import ActionServer
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wipe_msgs.action import ExecuteTrajectory, WipeTable
from wipe_msgs.msg import ObstacleArray, WipeAction
from wipe_msgs.srv import PlanTrajectory, PlanWipe
from wipe_ros import rosenv


def start_executive() -> subprocess.Popen:
    """``python -m wipe_planner.executive`` on wall time, with short settle and plan timeouts."""
    return subprocess.Popen(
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


class FakeWorld:
    """A table whose dirt is a row of spill blobs; each executed wipe erases the blob it was aimed at."""

    def __init__(self, node, blobs: int, controller: bool = True):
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
        self.obstacles_pub = node.create_publisher(ObstacleArray, "/perception/obstacles", 1)
        self.joints_pub = node.create_publisher(JointState, "/joint_states", 1)
        self.publishing = {"/perception/obstacles": True, "/joint_states": True}  # False: that input stops
        node.create_timer(0.05, self.publish)
        node.create_service(PlanWipe, "/planner/plan_wipe", self.plan)
        node.create_service(PlanTrajectory, "/trajopt/plan", self.optimize)
        self.map_clears = 0
        node.create_service(Trigger, "/perception/clear_map", self.clear_map)
        if controller:
            self.server = ActionServer(node, ExecuteTrajectory, "/control/execute", self.execute)

    def publish(self):
        msg = Image(height=64, width=64, encoding="mono8", step=64, data=self.mask.tobytes())
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = "table"
        self.pub.publish(msg)
        if self.publishing["/perception/obstacles"]:
            self.obstacles_pub.publish(ObstacleArray(header=Header(stamp=msg.header.stamp, frame_id="world")))
        if self.publishing["/joint_states"]:
            self.joints_pub.publish(JointState(header=Header(stamp=msg.header.stamp)))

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
