"""YAML <-> message conversion (wipe_ros2cli.message) and type loading, in-process, over every
installed interface type: what `echo` prints must read back through `pub` to the same message."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from wipe_ros2cli.errors import CliError
from wipe_ros2cli.interfaces import definition_text, list_interfaces, load_type, split_type_name, type_name
from wipe_ros2cli.message import field_reader, from_data, parse_yaml, to_data, to_yaml

sys.path.insert(0, str(Path(__file__).parents[1] / "wipe_msgs"))
from samples import sample  # noqa: E402

PARTS = {"msg": (None,), "srv": ("Request", "Response"), "action": ("Goal", "Result", "Feedback")}


def every_message_class():
    """Every message class installed: each msg, and the parts of each srv and action."""
    for pkg, names in list_interfaces().items():
        for name in names:
            kind = name.split("/")[0]
            cls = load_type(f"{pkg}/{name}")
            for part in PARTS[kind]:
                yield cls if part is None else getattr(cls, part)


def test_every_installed_type_survives_echo_then_pub():
    classes = list(every_message_class())
    packages = {type_name(c).split("/")[0] for c in classes}
    assert {
        "std_msgs",
        "geometry_msgs",
        "sensor_msgs",
        "nav_msgs",
        "trajectory_msgs",
        "visualization_msgs",
        "builtin_interfaces",
        "wipe_msgs",
    } <= packages
    for cls in classes:
        msg = sample(cls)
        text = to_yaml(to_data(msg, truncate_length=None))
        assert from_data(cls, parse_yaml(text)) == msg, type_name(cls)
        assert from_data(cls, parse_yaml(to_yaml(to_data(msg, truncate_length=None), flow=True))) == msg


def test_output_follows_ros2cli():
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    assert to_yaml(to_data(Twist())) == (
        "linear:\n  x: 0.0\n  y: 0.0\n  z: 0.0\nangular:\n  x: 0.0\n  y: 0.0\n  z: 0.0\n"
    )
    assert to_yaml(to_data(String(data=""))) == "data: ''\n"
    assert to_yaml(to_data(String(data="1.0"))) == "data: '1.0'\n"  # quoted: it is not a float
    assert to_yaml(1e-300) == "1.0e-300\n" and to_yaml(float("nan")) == ".nan\n"


def test_large_arrays_and_strings_are_summarised():
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    image = Image(width=64, height=64, encoding="mono8", step=64, data=bytes(4096))
    assert to_data(image)["data"] == "<sequence type: uint8, length: 4096>"
    assert to_data(image, truncate_length=None)["data"] == [0] * 4096
    assert to_data(Odometry())["pose"]["covariance"] == [0.0] * 36  # 36 <= 128: printed in full
    assert to_data(Odometry(), no_arr=True)["pose"]["covariance"] == "<array type: double[36]>"
    assert to_data(String(data="x" * 200))["data"] == "x" * 128 + "..."
    assert to_data(String(data="abc"), no_str=True)["data"] == "<string length: 3>"


def test_arrays_bytes_and_bounds():
    from rcl_interfaces.msg import ParameterDescriptor, ParameterValue
    from shape_msgs.msg import SolidPrimitive
    from std_msgs.msg import ByteMultiArray
    from visualization_msgs.msg import Marker

    assert from_data(ByteMultiArray, {"data": [0, 255]}).data == [b"\x00", b"\xff"]
    assert from_data(ParameterValue, parse_yaml("{byte_array_value: !!binary AP8=}")).byte_array_value == [
        b"\x00",
        b"\xff",
    ]
    marker = from_data(Marker, {"points": [{"x": 1}, {"y": 2.5}], "colors": [{"r": 1.0, "a": 1}]})
    assert [(p.x, p.y) for p in marker.points] == [(1.0, 0.0), (0.0, 2.5)] and marker.colors[0].a == 1.0
    assert np.allclose(from_data(SolidPrimitive, {"dimensions": [1, 2, 3]}).dimensions, [1, 2, 3])
    for data, message in (
        ({"dimensions": [1, 2, 3, 4]}, "expected at most 3 elements"),
        ({"dimensions": 1}, "expected a list"),
        ({"dimensions": ["a"]}, "field 'dimensions[0]': expected a number"),
    ):
        with pytest.raises(CliError, match=message.replace("[", r"\[")):
            from_data(SolidPrimitive, data)
    with pytest.raises(CliError, match="expected exactly 36 elements"):
        from_data(load_type("geometry_msgs/msg/PoseWithCovariance"), {"covariance": [0.0]})
    with pytest.raises(CliError, match="at most 1 elements"):
        from_data(ParameterDescriptor, {"integer_range": [{}, {}]})
    with pytest.raises(CliError, match="at most 256 characters"):
        from_data(load_type("rmw_dds_common/msg/NodeEntitiesInfo"), {"node_name": "n" * 257})


def test_scalar_checks():
    from std_msgs.msg import Bool, Int8, UInt64

    assert from_data(Int8, {"data": -128}).data == -128 and from_data(Int8, {"data": 3.0}).data == 3
    assert from_data(UInt64, {"data": 2**64 - 1}).data == 2**64 - 1
    for cls, value, message in (
        (Int8, 128, r"in \[-128, 127\]"),
        (UInt64, -1, "in \\[0, "),
        (Int8, 1.5, "an integer"),
        (Int8, True, "a number"),
        (Bool, "yes", "true or false"),
    ):
        with pytest.raises(CliError, match=message):
            from_data(cls, {"data": value})


def test_time_and_header_shorthands():
    from sensor_msgs.msg import JointState

    before = __import__("time").time()
    state = from_data(JointState, {"header": "auto", "name": ["base_x"], "position": [0.5]})
    assert before - 1 <= state.header.stamp.sec <= before + 1 and state.name == ["base_x"]
    assert from_data(load_type("std_msgs/msg/Header"), {"stamp": "now"}).stamp.sec >= int(before)


def test_unknown_fields_and_bad_shapes_name_the_field():
    from wipe_msgs.srv import PlanWipe

    with pytest.raises(CliError, match=r"'mask.widht' is not a field of sensor_msgs/msg/Image \(its fields: header,"):
        from_data(PlanWipe.Request, {"mask": {"widht": 64}})
    with pytest.raises(CliError, match="the message: expected a mapping of wipe_msgs/srv/PlanWipe_Request"):
        from_data(PlanWipe.Request, [1, 2])
    with pytest.raises(CliError, match="invalid YAML"):
        parse_yaml("{a: [")


def test_field_reader():
    from nav_msgs.msg import Odometry

    odom = Odometry()
    odom.pose.pose.position.x = 1.5
    assert field_reader(Odometry, "pose.pose.position")(odom) == {"x": 1.5, "y": 0.0, "z": 0.0}
    assert field_reader(Odometry, "pose.pose.position.x")(odom) == 1.5
    with pytest.raises(CliError, match="'pose.pose.position.x' is a double, which has no field 'y'"):
        field_reader(Odometry, "pose.pose.position.x.y")
    with pytest.raises(CliError, match="geometry_msgs/msg/PoseWithCovariance has no field 'nope'"):
        field_reader(Odometry, "pose.nope")


def test_type_names():
    assert split_type_name("std_msgs/msg/String") == ("std_msgs", "msg", "String")
    assert split_type_name("std_msgs/String", "msg") == ("std_msgs", "msg", "String")
    assert type_name(load_type("std_msgs/String", "msg")) == "std_msgs/msg/String"
    assert type_name(load_type("wipe_msgs/WipeTable")) == "wipe_msgs/action/WipeTable"  # first kind that exists
    for name, kind, message in (
        ("std_msgs", "msg", "invalid type name"),
        ("std_msgs/msgs/String", None, "invalid"),
        ("std_msgs/msg/Nope", "msg", "unknown msg type"),
        ("nopkg/msg/X", "msg", "unknown msg"),
        ("std_srvs/srv/Trigger", "msg", "is a srv type, but a msg type is needed"),
    ):
        with pytest.raises(CliError, match=message):
            load_type(name, kind)


def test_definition_text_options():
    full = definition_text("geometry_msgs/msg/PoseStamped")
    assert full.splitlines()[0].startswith("# A Pose with reference coordinate frame")
    assert "\t\tfloat64 w 1" in full.splitlines()  # nested two levels, default value kept
    assert not any(line.startswith("\t") and "#" in line for line in full.splitlines())  # nested comments dropped
    assert "#" not in definition_text("geometry_msgs/msg/PoseStamped", no_comments=True)
    assert any(
        line.startswith("\t") and "#" in line
        for line in definition_text("sensor_msgs/msg/CameraInfo", all_comments=True).splitlines()
    )
