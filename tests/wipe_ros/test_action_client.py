"""LockedActionClient: a goal sent from one thread while a multi-threaded executor spins in another
is never lost, even when the response is processed before rclpy records the request."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient, ActionServer  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402

from wipe_msgs.action import ExecuteTrajectory  # noqa: E402
from wipe_ros.action_client import LockedActionClient  # noqa: E402


class SlowHandle:
    """The client's C handle, with a pause after sending a goal: the window in which rclpy has
    sent the request but not yet recorded its future, widened so the race happens every time."""

    def __init__(self, handle):
        self._handle = handle

    def send_goal_request(self, request):
        sequence = self._handle.send_goal_request(request)
        time.sleep(0.3)
        return sequence

    def __getattr__(self, name):
        return getattr(self._handle, name)


@pytest.fixture
def graph():
    rclpy.init()
    node = rclpy.create_node("action_client_race")
    ActionServer(node, ExecuteTrajectory, "/race/execute", lambda h: (h.succeed(), ExecuteTrajectory.Result())[1])
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def goal_accepted(node, client_class) -> bool:
    client = client_class(node, ExecuteTrajectory, "/race/execute")
    assert client.wait_for_server(timeout_sec=10.0)
    client._client_handle = SlowHandle(client._client_handle)
    future = client.send_goal_async(ExecuteTrajectory.Goal(force_setpoint=10.0))
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    return done.wait(3.0) and future.result().accepted


def test_the_locked_client_never_loses_a_goal_response(graph):
    assert goal_accepted(graph, LockedActionClient)


def test_the_plain_client_loses_it_in_that_window(graph):
    """The race this class exists for: if rclpy ever records the future before sending, this
    test fails and LockedActionClient can go."""
    assert not goal_accepted(graph, ActionClient)
