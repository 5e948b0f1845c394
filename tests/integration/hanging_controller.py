"""A /control/execute server that accepts a goal, prints "executing" and never finishes: the
controller of tests/integration/test_executive_faults.py, killed there mid-wipe."""

from __future__ import annotations

import time

import rclpy
from rclpy.action import ActionServer
from rclpy.executors import MultiThreadedExecutor

from wipe_msgs.action import ExecuteTrajectory


def execute(goal_handle):
    print("executing", flush=True)
    while True:
        time.sleep(1.0)


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("hanging_controller")
    ActionServer(node, ExecuteTrajectory, "/control/execute", execute)
    print("ready", flush=True)
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    executor.spin()


if __name__ == "__main__":
    main()
