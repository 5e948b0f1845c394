"""The trajopt node in its own process and a client of it, for the node tests; requests alike."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Vector3
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_msgs.srv import PlanTrajectory
from wipe_sim.robot import HOME_ARM_Q, JOINT_NAMES

CHAIRS = ((1.1, -0.85, np.pi / 2), (1.95, 0.1, np.pi))
GOOD = WipeAction(x=0.5, y=0.12, theta=np.pi / 2, length=0.3)


def chair_boxes() -> ObstacleArray:
    boxes = []
    for i, (x, y, yaw) in enumerate(CHAIRS):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, 0.455
        pose.orientation.z, pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
        boxes.append(ObstacleBox(id=f"chair_{i}", pose=pose, size=Vector3(x=0.42, y=0.42, z=0.91)))
    return ObstacleArray(boxes=boxes)


def start_state(names=JOINT_NAMES, base=(0.0, 0.0, 0.0)) -> JointState:
    return JointState(name=list(names), position=[*map(float, base), *map(float, HOME_ARM_Q)])


@dataclass
class Trajopt:
    proc: object
    node: object
    executor: object
    client: object
    published: list
    paths: list

    def call_async(self, **request):
        return self.client.call_async(PlanTrajectory.Request(**request))

    def call(self, timeout: float = 60.0, **request) -> PlanTrajectory.Response:
        future = self.call_async(**request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), "no answer from /trajopt/plan"
        return future.result()

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def stamp(self, offset: float = 0.0) -> Time:
        """The client's clock (the node's: both wall time here) plus ``offset`` seconds."""
        t = self.node.get_clock().now().nanoseconds * 1e-9 + offset
        return Time(sec=int(t), nanosec=int((t % 1.0) * 1e9))


@contextlib.contextmanager
def running(start_node, client_node, **params):
    """A started wipe_trajopt node with ``params`` and a client of it, once /trajopt/plan is offered."""
    proc = start_node("wipe_trajopt.node", **params)
    try:
        with client_node("test_trajopt_client") as (node, executor):
            published: list[JointTrajectory] = []
            node.create_subscription(JointTrajectory, "/trajopt/trajectory", published.append, 10)
            paths: list[Path] = []
            node.create_subscription(Path, "/trajopt/tool_path", paths.append, 10)
            client = node.create_client(PlanTrajectory, "/trajopt/plan")
            deadline = time.monotonic() + 90.0
            while not client.wait_for_service(timeout_sec=0.5):
                assert proc.poll() is None, f"trajopt node died: {proc.communicate()[1]}"
                assert time.monotonic() < deadline, "trajopt node did not offer /trajopt/plan within 90 s"
            yield Trajopt(proc, node, executor, client, published, paths)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
