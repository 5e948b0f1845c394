"""The executive when a peer dies: its controller killed (SIGKILL) mid-wipe, the goal aborts
within seconds and names the controller, instead of waiting out the execute timeout (300 s)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from fake_world import FakeWorld, send, start_executive  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402

from wipe_msgs.action import WipeTable  # noqa: E402
from wipe_ros import rosenv  # noqa: E402


def test_a_controller_killed_mid_wipe_aborts_the_goal_naming_it():
    executive = start_executive()
    controller = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("hanging_controller.py"))],
        env=rosenv.child_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("fake_world")
    world = FakeWorld(node, blobs=1, controller=False)  # noqa: F841 (its timer and services serve the executive)
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    killed = []

    def kill_when_executing():
        for line in controller.stdout:
            if line.strip() == "executing":
                controller.kill()
                killed.append(time.monotonic())
                return

    threading.Thread(target=kill_when_executing, daemon=True).start()
    try:
        client = ActionClient(node, WipeTable, "/wipe_table")
        assert client.wait_for_server(timeout_sec=30.0), "executive did not come up"
        result, _ = send(client, "spills", max_wipes=5, timeout=60.0)  # fails on "no result in time" without the check
        assert killed, "the wipe never reached the controller"
        assert time.monotonic() - killed[0] < 8.0  # Fast DDS lease (3 s) + vanish_time (1 s) + margin
        assert not result.success
        assert "/control/execute" in result.message and "left the graph" in result.message, result.message
    finally:
        controller.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        executive.terminate()
        out, _ = executive.communicate(timeout=10)
    assert "Traceback" not in out, out
