"""wipe_ros.convert's TFMessages: built from edges, read back, and packed straight into CDR bytes."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from tf2_msgs.msg import TFMessage

from wipe_ros.convert import TFPacker, tf_edges, tf_message

FRAMES = [("world", "table"), ("odom", "base_link"), ("arm_link_6", "arm_link_7"), ("a", "a_frame_with_a_long_name")]


def _random_transforms(rng, n):
    q = rng.normal(size=(n, 4))
    return rng.normal(size=(n, 3)) * 3, q / np.linalg.norm(q, axis=1, keepdims=True)


def test_a_tf_message_reads_back_as_its_edges():
    t, q = _random_transforms(np.random.default_rng(0), len(FRAMES))
    msg = tf_message([(p, c, t[i], q[i]) for i, (p, c) in enumerate(FRAMES)], Time(sec=3, nanosec=7))
    assert all((ts.header.stamp.sec, ts.header.stamp.nanosec) == (3, 7) for ts in msg.transforms)
    for (parent, child, t_i, q_i), (p, c), t_ref, q_ref in zip(tf_edges(msg), FRAMES, t, q):
        assert (parent, child) == (p, c)
        np.testing.assert_array_equal(t_i, t_ref)
        np.testing.assert_array_equal(q_i, q_ref)


def test_packed_tf_bytes_are_the_serialized_message_for_any_values_and_stamp():
    """TFPacker's bytes deserialize to the message tf_message builds, and equal rclpy's own
    serialization of it, for random transforms and stamps (CDR padding aside: compared as messages)."""
    packer = TFPacker(FRAMES)
    rng = np.random.default_rng(1)
    for _ in range(20):
        t, q = _random_transforms(rng, len(FRAMES))
        stamp = Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, 999_999_999)))
        expected = tf_message([(p, c, t[i], q[i]) for i, (p, c) in enumerate(FRAMES)], stamp)
        raw = packer.pack(stamp, t, q)
        assert deserialize_message(raw, TFMessage) == expected
        assert len(raw) == len(serialize_message(expected))
