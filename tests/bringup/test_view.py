"""The Foxglove live view: a WebSocket client gets the server's info and channel list, the CDR
bytes of what it subscribes to (latched messages too, on joining late) and the sim's time; the
committed layout is the one bringup.foxglove_layout builds."""

from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message

from bringup import foxglove_layout, view
from bringup.record import Offer
from bringup.view import MESSAGE_DATA, TIME, Client

sys.path.insert(0, str(Path(__file__).parents[1] / "wipe_msgs"))
from peers import interrupt  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_committed_layout_is_the_one_the_module_builds():
    assert foxglove_layout.LAYOUT_FILE.read_text() == foxglove_layout.layout().to_json() + "\n"
    text = foxglove_layout.LAYOUT_FILE.read_text()
    for topic in ("/robot_description", "/perception/dirt_grid", "/trajopt/tool_path", "/control/force_setpoint"):
        assert topic in text


def test_clock_ns_reads_a_serialized_clock():
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = 1234, 567_890_123
    assert view.clock_ns(serialize_message(msg)) == 1234_567_890_123


def test_a_client_gets_the_channels_the_bytes_and_a_latched_message_when_it_joins_late():
    from std_msgs.msg import String

    live = view.LiveView(port=0)
    try:
        latched = live.add_topic("/robot_description", "std_msgs/msg/String", [Offer(durability="transient_local")])
        data = serialize_message(String(data="<robot/>"))
        live.write(latched, data, log_time=5)  # before any client
        client = Client(live.port)
        info = client.op("serverInfo")
        assert info["name"] == "table wiping" and "time" in info["capabilities"]
        ch = client.channels({"/robot_description"})["/robot_description"]
        assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", "std_msgs/msg/String", "ros2msg")
        assert "string data" in ch["schema"]
        client.subscribe(ch["id"])
        payload = client.binary(MESSAGE_DATA)
        sub_id, log_time = struct.unpack_from("<IQ", payload)
        assert (sub_id, log_time, payload[12:]) == (7, 5, data)
        client.close()
    finally:
        live.close()


CLOCK_AND_DESCRIPTION = """
import rclpy, time
from rclpy.qos import QoSProfile, DurabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("_view_test_publishers")
latch = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
latched = node.create_publisher(String, "/robot_description", latch)
latched.publish(String(data="<robot name='test'/>"))
clock = node.create_publisher(Clock, "/clock", 10)
print("up", flush=True)
t = 0
try:
    while rclpy.ok():
        t += 10_000_000
        clock.publish(Clock(clock=rclpy.time.Time(nanoseconds=t).to_msg()))
        time.sleep(0.01)
except KeyboardInterrupt:
    pass
"""


@pytest.mark.timeout(90)
def test_the_view_node_serves_the_graph_within_2_s_with_the_sims_time(start_node):
    from wipe_ros.rosenv import child_env

    pubs = subprocess.Popen(
        [sys.executable, "-c", CLOCK_AND_DESCRIPTION], env=child_env(), stdout=subprocess.PIPE, text=True
    )
    port = free_port()
    try:
        assert pubs.stdout.readline().strip() == "up"
        t0 = time.monotonic()
        node = start_node("bringup.record_node", merge_output=True, output="", view_port=port, discovery_period=0.3)
        client = Client(port, timeout=10.0)
        client.op("serverInfo")
        started = time.monotonic() - t0
        assert started < 2.0, f"server info {started:.2f} s after the process started"
        channels = client.channels({"/robot_description", "/clock"})
        client.subscribe(channels["/robot_description"]["id"])
        payload = client.binary(MESSAGE_DATA)
        assert b"<robot name='test'/>" in payload[12:]
        (t_view,) = struct.unpack("<Q", client.binary(TIME))
        assert 0 < t_view < 1e12  # the publishers' sim time (ns from 0), not the wall clock
        client.close()
        node.send_signal(signal.SIGINT)
        out = node.communicate(timeout=15)[0]
        assert node.returncode == 0, out
        assert "to the live view" in out
    finally:
        interrupt(pubs)
