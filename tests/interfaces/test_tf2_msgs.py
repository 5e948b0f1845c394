"""tf2_msgs, built from its definition (interfaces/tf2_msgs): the same type as ROS 2 Jazzy's, down to
the RIHS01 type hash that DDS endpoints compare before they match."""

from __future__ import annotations

import json
from pathlib import Path

import rclpy
from tf2_msgs.msg import TFMessage

from wipe_ros.rosenv import ament_prefix

SOURCE = Path(__file__).parents[2] / "interfaces" / "tf2_msgs" / "msg" / "TFMessage.msg"
# ros2/geometry2, branch jazzy (tf2_msgs 0.36.4): tf2_msgs/msg/TFMessage.msg, the whole file.
UPSTREAM_DEFINITION = "geometry_msgs/TransformStamped[] transforms\n"
# The hash a ROS 2 Jazzy installation gives tf2_msgs/msg/TFMessage: it is in the rmw_zenoh key
# expressions of /tf and /tf_static captured from Jazzy systems (e.g. static_transform_publisher's).
UPSTREAM_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def test_the_definition_is_upstreams_and_is_the_installed_one():
    installed = Path(ament_prefix()) / "share" / "tf2_msgs" / "msg" / "TFMessage.msg"
    assert SOURCE.read_text() == UPSTREAM_DEFINITION
    assert installed.read_text() == UPSTREAM_DEFINITION
    assert TFMessage.get_fields_and_field_types() == {"transforms": "sequence<geometry_msgs/TransformStamped>"}


def test_the_type_hash_is_jazzys_in_the_type_description_and_on_the_wire():
    description = Path(ament_prefix()) / "share" / "tf2_msgs" / "msg" / "TFMessage.json"
    hashes = {h["type_name"]: h["hash_string"] for h in json.loads(description.read_text())["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == UPSTREAM_HASH
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("tf2_msgs_hash_probe", context=context)
        node.create_publisher(TFMessage, "/tf2_msgs_hash_probe", 1)
        (info,) = node.get_publishers_info_by_topic("/tf2_msgs_hash_probe")
        advertised = f"RIHS{info.topic_type_hash.version:02d}_{info.topic_type_hash.value.hex()}"
        assert advertised == UPSTREAM_HASH
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
