"""Every wipe_msgs message, service and action between two processes (this one and
roundtrip_peer.py), over the real middleware, with every field set to a non-default value."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from roundtrip_peer import FEEDBACK_K, REQUEST_K, RESPONSE_K, RESULT_K, interfaces, load  # noqa: E402
from peers import node_process  # noqa: E402
from samples import sample  # noqa: E402

TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def peer():
    with node_process(HERE / "roundtrip_peer.py") as (proc, _):
        yield proc


class Side:
    """This process's side: a node in its own rclpy context (other tests' contexts stay apart)."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("roundtrip_test", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, what: str) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while not done():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self.context.destroy()  # the DDS participant goes now, not when garbage-collected


@pytest.fixture(scope="module")
def side(peer):
    side = Side()
    yield side
    side.close()


def test_every_interface_is_covered():
    assert interfaces("msg") == ["ObstacleArray", "ObstacleBox", "WipeAction"]
    assert interfaces("srv") == ["PlanTrajectory", "PlanWipe"]
    assert interfaces("action") == ["ExecuteTrajectory", "WipeTable"]


def test_sample_sets_every_field_away_from_its_default():
    for kind, parts in (("msg", (None,)), ("srv", ("Request", "Response")), ("action", ("Goal", "Result", "Feedback"))):
        for name in interfaces(kind):
            for part in parts:
                cls = load(kind, name) if part is None else getattr(load(kind, name), part)
                for field in cls.get_fields_and_field_types():
                    assert getattr(sample(cls), field) != getattr(cls(), field), (name, part, field)


@pytest.mark.parametrize("name", interfaces("msg"))
def test_message_round_trip(side, name):
    cls = load("msg", name)
    sent, received = sample(cls, REQUEST_K), []
    publisher = side.node.create_publisher(cls, f"/rt/msg/{name}", 10)
    side.node.create_subscription(cls, f"/rt/msg/{name}/echo", received.append, 10)
    side.spin_until(lambda: publisher.get_subscription_count() > 0, f"the peer's /rt/msg/{name}")
    next_send = 0.0
    while not received:  # a message sent before the peer's reader matched ours is lost: resend
        if time.monotonic() >= next_send:
            publisher.publish(sent)
            next_send = time.monotonic() + 0.5
        side.spin_until(lambda: received or time.monotonic() >= next_send, f"the echo of {name}")
    assert received[0] == sent
    assert received[0] != cls()


@pytest.mark.parametrize("name", interfaces("srv"))
def test_service_round_trip(side, name):
    srv = load("srv", name)
    client = side.node.create_client(srv, f"/rt/srv/{name}")
    side.spin_until(client.service_is_ready, f"/rt/srv/{name}")
    future = client.call_async(sample(srv.Request, REQUEST_K))
    side.spin_until(future.done, f"the response of {name}")
    # The peer answers with samples only when the request arrived intact.
    assert future.result() == sample(srv.Response, RESPONSE_K)


@pytest.mark.parametrize("name", interfaces("action"))
def test_action_round_trip(side, name):
    action = load("action", name)
    client = ActionClient(side.node, action, f"/rt/action/{name}")
    side.spin_until(client.server_is_ready, f"/rt/action/{name}")
    feedback = []
    sent = client.send_goal_async(sample(action.Goal, REQUEST_K), feedback_callback=lambda fb: feedback.append(fb.feedback))
    side.spin_until(sent.done, f"the goal response of {name}")
    assert sent.result().accepted
    result = sent.result().get_result_async()
    side.spin_until(result.done, f"the result of {name}")
    assert result.result().status == GoalStatus.STATUS_SUCCEEDED, "the peer aborts a goal that did not arrive intact"
    assert result.result().result == sample(action.Result, RESULT_K)
    assert feedback and all(f == sample(action.Feedback, FEEDBACK_K) for f in feedback)
