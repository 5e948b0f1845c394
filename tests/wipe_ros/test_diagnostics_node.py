"""/diagnostics of a node in its own process (the perception node, the cheapest to start): a
DiagnosticArray at 1 Hz named after the node, with its inputs' ages, STALE naming an input that
stopped; and the project's ``ros2 topic echo /diagnostics`` prints it readably."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from wipe_ros.health import OK, STALE  # noqa: E402
from wipe_ros.rosenv import child_env  # noqa: E402

NAME = "wipe_perception"
MAX_AGE = 1.0  # the node's max_sensor_age in this test (s)


@pytest.fixture(scope="module")
def perception(start_node, client_node):
    """(reports of wipe_perception as they arrive, spin_for(seconds, publish_odom)), the node running."""
    proc = start_node("wipe_perception.node", merge_output=True, max_sensor_age=MAX_AGE)
    with client_node("diagnostics_test") as (node, executor):
        reports = []
        node.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: reports.extend(s for s in m.status if s.name == NAME), 10
        )
        odom = node.create_publisher(Odometry, "/odom", 10)

        def spin_for(seconds: float, publish_odom: bool) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if publish_odom:
                    msg = Odometry()
                    msg.header.stamp = node.get_clock().now().to_msg()
                    msg.pose.pose.orientation.w = 1.0
                    odom.publish(msg)
                executor.spin_once(timeout_sec=0.1)
            assert proc.poll() is None, f"perception died: {proc.communicate()[0]}"

        deadline = time.monotonic() + 60.0  # the first report: once the process has imported and started
        while not reports:
            assert time.monotonic() < deadline, "no /diagnostics from wipe_perception within 60 s"
            spin_for(0.2, publish_odom=True)
        yield reports, spin_for
    proc.terminate()
    out, _ = proc.communicate(timeout=20)
    assert "Traceback" not in out, out


def values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_a_report_a_second_named_after_the_node_with_each_inputs_rate_and_age(perception):
    reports, spin_for = perception
    seen = len(reports)
    spin_for(3.0, publish_odom=True)
    assert len(reports) - seen >= 2  # 1 Hz of wall time
    status = reports[-1]
    assert status.name == status.hardware_id == NAME
    got = values(status)
    assert float(got["/odom age (s)"]) < MAX_AGE and float(got["/odom rate (Hz)"]) > 2.0
    assert got["/odom age limit (s)"] == "1" and got["/lidar/points age (s)"] == "none received"
    assert got["last error"] == "none" and "mask compute last (ms)" not in got  # no frame yet
    # the camera and the LiDAR never came: STALE, naming them (and the optional /joint_states), not the fresh /odom
    assert status.level[0] == STALE and "/camera/color/image_raw: none received" in status.message
    assert "/joint_states: none received" in status.message and "/odom" not in status.message


def test_an_input_that_stops_goes_stale_and_is_named_with_its_age(perception):
    reports, spin_for = perception
    spin_for(1.5, publish_odom=True)
    assert "/odom" not in reports[-1].message
    seen = len(reports)
    spin_for(MAX_AGE + 2.5, publish_odom=False)
    status = reports[-1]
    assert len(reports) > seen and status.level[0] == STALE
    assert "/odom: " in status.message and f"s old (limit {MAX_AGE:g} s)" in status.message
    assert float(values(status)["/odom age (s)"]) > MAX_AGE
    assert OK < STALE  # the level is diagnostic_msgs' byte: OK 0 ... STALE 3


def test_ros2_topic_echo_prints_the_diagnostic_array_readably(perception):
    _, spin_for = perception
    ros2 = str(Path(sys.executable).with_name("ros2"))
    proc = subprocess.Popen(
        [ros2, "topic", "echo", "--once", "--timeout", "30", "/diagnostics"],
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    while proc.poll() is None:
        spin_for(0.2, publish_odom=False)
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    msg = yaml.safe_load(out.split("---\n")[0])
    (status,) = [s for s in msg["status"] if s["name"] == NAME]
    assert status["level"] == STALE and status["hardware_id"] == NAME  # a number, not a raw byte
    keys = {kv["key"]: kv["value"] for kv in status["values"]}
    assert "/odom age (s)" in keys and "last error" in keys
    assert set(msg["header"]["stamp"]) == {"sec", "nanosec"}
