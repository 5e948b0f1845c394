"""wipe_ros.latest.LatestReader: the newest message of a topic, taken when asked, with no executor."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from sensor_msgs.msg import JointState  # noqa: E402

from wipe_ros.latest import LatestReader  # noqa: E402


def test_take_gives_the_newest_message_and_how_many_came_since_the_last_take(client_node):
    with client_node("latest_test") as (node, executor):
        reader = LatestReader(node, JointState, "/latest_test/joint_states")
        publisher = node.create_publisher(JointState, "/latest_test/joint_states", 10)
        assert reader.take() == (None, 0)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1:  # discovery
            assert time.monotonic() < deadline
            time.sleep(0.05)

        def publish(seconds: int) -> None:
            msg = JointState()
            msg.header.stamp.sec = seconds
            publisher.publish(msg)
            time.sleep(0.01)

        for k in range(1, 6):
            publish(k)
        time.sleep(0.2)
        msg, new = reader.take()
        assert msg.header.stamp.sec == 5 and new == 1  # the newest only; how many before it: unknown at first
        assert reader.take() == (msg, 0)  # nothing newer: the last one again
        publish(6)
        publish(7)
        time.sleep(0.2)
        msg, new = reader.take()
        assert msg.header.stamp.sec == 7 and new == 2  # from the publisher's sequence numbers
        reader.destroy()
