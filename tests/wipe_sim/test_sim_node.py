"""The sim node in a real process: topics, commands, rejections, reset and a clean shutdown."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from peers import interrupt
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2, PointField
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from wipe_msgs.msg import ObstacleArray
from wipe_ros import rosenv
from wipe_ros.convert import tf_edges
from wipe_sim import frames, robot
from wipe_sim.world import TABLE_POSE, T_world_table

TOPICS = {
    "/clock": Clock,
    "/joint_states": JointState,
    "/odom": Odometry,
    "/wiper/wrench": WrenchStamped,
    "/camera/color/image_raw": Image,
    "/camera/depth/image_raw": Image,
    "/camera/camera_info": CameraInfo,
    "/lidar/points": PointCloud2,
    "/sim/dirt_truth": Image,
    "/sim/obstacles_truth": ObstacleArray,
    "/sim/markers": MarkerArray,
    "/sim/truth_summary": String,
}
BOX = (-1.0, 1.0, 0.4, 0.3, 0.5, 0.3)  # an extra box obstacle: cx, cy, sx, sy, sz, yaw
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
W, H, VFOV = 160, 120, 50.0


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    log = tmp_path_factory.mktemp("sim") / "sim.log"
    args = [
        "-p",
        f"camera_width:={W}",
        "-p",
        f"camera_height:={H}",
        "-p",
        f"camera_vfov:={VFOV}",
        "-p",
        "n_particles:=60",
        "-p",
        "seed:=1",
        "-p",
        "camera_rate:=4.0",
        "-p",
        "lidar_rate:=4.0",
        "-p",
        f"boxes:=[{','.join(map(str, BOX))}]",
    ]
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wipe_sim.node", "--ros-args", *args],
            env=rosenv.child_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("sim_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    last: dict[str, object] = {}
    for topic, kind in TOPICS.items():
        qos = qos_profile_sensor_data if topic.startswith(("/camera", "/lidar")) else 10
        if topic in ("/sim/obstacles_truth", "/sim/markers"):
            qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(kind, topic, lambda m, t=topic: last.__setitem__(t, m), qos)
    probe = Probe(proc, node, executor, last, log)
    yield probe
    if proc.poll() is None:
        interrupt(proc)
    node.destroy_node()
    rclpy.shutdown(context=context)


class Probe:
    def __init__(self, proc, node, executor, last, log):
        self.proc, self.node, self.executor, self.last, self.log = proc, node, executor, last, log
        self.cmd_vel = node.create_publisher(Twist, "/cmd_vel", 10)
        self.arm = node.create_publisher(JointState, "/arm/joint_commands", 10)

    def spin(self, seconds: float, until=lambda: False, publish=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            assert self.proc.poll() is None, self.log.read_text()
            if publish is not None:
                publish()
            self.executor.spin_once(timeout_sec=0.05)
            if until():
                return True
        return False

    def sim_time(self) -> float:
        c = self.last["/clock"].clock
        return c.sec + 1e-9 * c.nanosec

    def call(self, srv_type, name, request):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=20.0)
        future = client.call_async(request)
        self.spin(30.0, until=future.done)
        assert future.done(), f"{name} did not answer"
        return future.result()

    def set_param(self, name: str, value: str):
        msg = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
        return self.call(SetParameters, "/wipe_sim/set_parameters", SetParameters.Request(parameters=[msg]))

    def pose(self) -> np.ndarray:
        o = self.last["/odom"].pose.pose
        return np.array([o.position.x, o.position.y, 2 * math.atan2(o.orientation.z, o.orientation.w)])


def test_every_topic_arrives_with_the_right_type_encoding_and_size(sim):
    assert sim.spin(60.0, until=lambda: len(sim.last) == len(TOPICS)), f"missing {set(TOPICS) - set(sim.last)}"
    js = sim.last["/joint_states"]
    assert tuple(js.name) == robot.JOINT_NAMES and len(js.position) == len(js.velocity) == 10
    np.testing.assert_allclose(js.position[3:], robot.HOME_ARM_Q, atol=0.02)
    odom = sim.last["/odom"]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert sim.last["/wiper/wrench"].header.frame_id == "wiper"
    rgb, depth, info = (
        sim.last[t] for t in ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/camera_info")
    )
    assert (rgb.encoding, rgb.width, rgb.height, rgb.step, len(rgb.data)) == ("rgb8", W, H, 3 * W, 3 * W * H)
    assert (depth.encoding, depth.width, depth.height, depth.step) == ("32FC1", W, H, 4 * W)
    z = np.frombuffer(bytes(depth.data), np.float32)
    assert np.isfinite(z).mean() > 0.99 and 0.3 < np.nanmedian(z) < 4.0
    assert rgb.header.frame_id == depth.header.frame_id == info.header.frame_id == "camera_optical_frame"
    f = 0.5 * H / math.tan(math.radians(VFOV) / 2)
    assert (info.width, info.height) == (W, H)
    np.testing.assert_allclose(np.reshape(info.k, (3, 3))[[0, 1], [0, 1]], [f, f])
    np.testing.assert_allclose(np.reshape(info.p, (3, 4))[:, :3], np.reshape(info.k, (3, 3)))
    cloud = sim.last["/lidar/points"]
    assert cloud.header.frame_id == "lidar_link" and cloud.width > 100 and cloud.point_step == 12
    assert [(fl.name, fl.offset, fl.datatype) for fl in cloud.fields] == [
        (a, 4 * i, PointField.FLOAT32) for i, a in enumerate("xyz")
    ]
    truth = sim.last["/sim/dirt_truth"]
    mask = np.frombuffer(bytes(truth.data), np.uint8)
    assert (truth.encoding, truth.width, truth.height, truth.header.frame_id) == ("mono8", 64, 64, "table")
    assert set(np.unique(mask)) == {0, 255} and 10 < (mask == 255).sum() < 64 * 64 / 4
    summary = json.loads(sim.last["/sim/truth_summary"].data)
    assert summary["dirt"]["start"] == summary["dirt"]["on_table"] == 60 and summary["dirt"]["in_bin"] == 0
    assert 10 < summary["dirty_cells"] < 64 * 64 / 4 and summary["t"] > 0
    assert summary["contacts"] == {} and summary["peak_pad_force"] == 0.0  # the arm rests at home, off the table
    obstacles = {b.id: b for b in sim.last["/sim/obstacles_truth"].boxes}
    assert set(obstacles) == {"table", "chair_0", "chair_1", "bin", "box_0"}
    box = obstacles["box_0"]
    np.testing.assert_allclose(
        [
            box.pose.position.x,
            box.pose.position.y,
            box.pose.position.z,
            box.size.x,
            box.size.y,
            box.size.z,
            2 * math.atan2(box.pose.orientation.z, box.pose.orientation.w),
        ],
        [BOX[0], BOX[1], BOX[4] / 2, *BOX[2:5], BOX[5]],
        atol=1e-9,
    )
    cubes = {m.id: m for m in sim.last["/sim/markers"].markers if m.ns == "world"}  # the same boxes, drawn
    labels = {m.id: m.text for m in sim.last["/sim/markers"].markers if m.ns == "world_ids"}
    assert sorted(labels.values()) == sorted(obstacles) and len(cubes) == len(obstacles)
    for i, name in labels.items():
        assert cubes[i].header.frame_id == "world" and cubes[i].pose == obstacles[name].pose
        assert cubes[i].scale == obstacles[name].size


def test_clock_ticks_at_its_rate_with_the_state_stream(sim):
    """/clock at clock_rate (120 Hz of sim time, default), each tick a joint-state stamp: every
    node on sim time deserializes each one (at the physics rate, 240 Hz, an idle node spent ~14 %
    of a core on them)."""
    ticks, states = [], []
    sub_c = sim.node.create_subscription(
        Clock, "/clock", lambda m: ticks.append(m.clock.sec + 1e-9 * m.clock.nanosec), 100
    )
    sub_j = sim.node.create_subscription(
        JointState, "/joint_states", lambda m: states.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec), 100
    )
    assert sim.spin(30.0, until=lambda: len(ticks) > 200)
    sim.node.destroy_subscription(sub_c)
    sim.node.destroy_subscription(sub_j)
    period = np.median(np.diff(ticks))
    assert period == pytest.approx(1 / 120, abs=1e-4)
    assert np.isin(np.round(ticks[10:-10], 6), np.round(states, 6)).mean() > 0.95


def test_commands_move_the_robot_and_bad_ones_are_rejected_while_it_keeps_running(sim):
    assert sim.spin(60.0, until=lambda: "/odom" in sim.last and "/clock" in sim.last)
    start, t0 = sim.pose(), sim.sim_time()
    forward = Twist()
    forward.linear.x = -0.2  # backwards: away from the table
    sim.spin(1.5, publish=lambda: sim.cmd_vel.publish(forward))
    moved = sim.pose() - start
    assert moved[0] < -0.05 and abs(moved[1]) < 0.01 and abs(moved[2]) < 0.01
    sim.spin(1.0)  # cmd_vel timeout: the base stops
    held = sim.pose()
    sideways = Twist()
    sideways.linear.y = 0.2
    nan = Twist()
    nan.angular.z = float("nan")
    fast, absurd = Twist(), Twist()
    fast.linear.x, absurd.angular.z = 5.0, 1e300
    for bad in (sideways, nan, fast, absurd):
        sim.spin(0.3, publish=lambda b=bad: sim.cmd_vel.publish(b))
    np.testing.assert_allclose(sim.pose(), held, atol=2e-3)
    bad_arm = [
        JointState(name=["base_x"], position=[0.1]),
        JointState(name=["arm_joint_1", "arm_joint_2"], position=[0.1]),
        JointState(name=["arm_joint_1"], position=[float("nan")]),
        JointState(name=["arm_joint_4"], position=[3.0]),
    ]
    q_before = np.array(sim.last["/joint_states"].position[3:])
    good = JointState(name=["arm_joint_2"], position=[q_before[1]])
    for bad in bad_arm:
        for _ in range(3):  # good, then bad: the good one stays (3 pairs: the sim's queue keeps them all)
            sim.arm.publish(good)
            sim.arm.publish(bad)
            sim.spin(0.07)
    sim.spin(0.5)
    np.testing.assert_allclose(sim.last["/joint_states"].position[3:], q_before, atol=2e-3)
    # A finite velocity far over the URDF's limit (a feed-forward) is clamped to it: a stream of them
    # holding a position keeps the arm there, instead of swinging it to the joint's limit.
    absurd = JointState(name=["arm_joint_2"], position=[q_before[1]], velocity=[1e300])
    sim.spin(0.5, publish=lambda: sim.arm.publish(absurd))
    assert abs(sim.last["/joint_states"].position[4] - q_before[1]) < 0.1
    q1 = robot.HOME_ARM_Q[0] + 0.3
    joint_1 = JointState(name=["arm_joint_1"], position=[q1])
    assert sim.spin(
        10.0,
        until=lambda: abs(sim.last["/joint_states"].position[3] - q1) < 0.01,
        publish=lambda: sim.arm.publish(joint_1),
    )
    assert sim.sim_time() > t0 + 2.0  # the clock kept going
    text = sim.log.read_text()
    assert "rejected /cmd_vel" in text and "linear.y" in text and "exceeds the limits" in text
    assert "rejected /arm/joint_commands" in text and "base_x" in text and "positions" in text
    assert "velocities clamped to the URDF limits (rad/s): arm_joint_2 1e+300 to ±1.484" in text


def test_stale_commands_brake_the_base_and_hold_the_arm_within_0_2_s(sim):
    """Base at 0.24 m/s, arm joint 1 at 0.72 rad/s, then no more commands (their sender died): at
    rest within 0.2 s of sim time, 0.3 s of wall time at this test."""
    assert sim.spin(60.0, until=lambda: "/joint_states" in sim.last and "/clock" in sim.last)
    states = []  # (arrival wall time, stamp, base speed, arm joint 1 speed)

    def on_state(m):
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        states.append((time.monotonic(), stamp, math.hypot(m.velocity[0], m.velocity[1]), abs(m.velocity[3])))

    sub = sim.node.create_subscription(JointState, "/joint_states", on_state, 100)
    back = Twist()
    back.linear.x = -0.24  # away from the table
    q0, t0 = sim.last["/joint_states"].position[3], sim.sim_time()
    sent = [-1.0]

    def publish():  # as wipe_control does: once a /clock tick, stamped with it, the position at that time
        if sim.sim_time() == sent[0]:
            return
        sent[0] = sim.sim_time()
        sim.cmd_vel.publish(back)
        command = JointState(name=["arm_joint_1"], position=[q0 + 0.72 * (sim.sim_time() - t0)], velocity=[0.72])
        command.header.stamp = sim.last["/clock"].clock
        sim.arm.publish(command)

    def moving():
        return len(states) > 10 and all(s[2] > 0.23 and abs(s[3] - 0.72) < 0.05 for s in states[-10:])

    assert sim.spin(10.0, until=moving, publish=publish), states[-10:]
    wall_last, stamp_last = time.monotonic(), sent[0]
    sim.spin(1.0)
    sim.node.destroy_subscription(sub)
    after = np.array([s for s in states if s[0] > wall_last])
    still = (after[:, 2] < 0.005) & (after[:, 3] < 0.01)
    assert still[-20:].all(), after[-20:]
    first = len(still) - np.argmin(still[::-1]) if not still.all() else 0  # the first of the last run at rest
    stop_sim, stop_wall = after[first, 1] - stamp_last, after[first, 0] - wall_last
    assert stop_sim <= 0.2 + 1e-6 and stop_wall <= 0.3, (
        f"at rest {stop_sim:.3f} s (sim), {stop_wall:.3f} s (wall) after the last command"
    )
    assert "no /cmd_vel for 0.05 s: base braking to rest" in sim.log.read_text()


def test_reset_rebuilds_the_scene_and_refuses_a_bad_one(sim):
    assert sim.spin(60.0, until=lambda: "/odom" in sim.last)
    t_before = sim.sim_time()
    result = sim.call(Trigger, "/sim/reset", Trigger.Request())
    assert result.success, result.message
    assert sim.spin(5.0, until=lambda: np.allclose(sim.pose(), 0.0, atol=1e-3))
    assert sim.sim_time() >= t_before  # no clock jump backwards
    assert sim.set_param("task", "spills").results[0].successful
    result = sim.call(Trigger, "/sim/reset", Trigger.Request())
    assert result.success and "spills" in result.message
    soup = sim.set_param("task", "soup").results[0]  # refused where it enters, with the reason
    assert not soup.successful and "unknown task" in soup.reason, soup.reason
    result = sim.call(Trigger, "/sim/reset", Trigger.Request())
    assert result.success and "spills" in result.message  # the refused value never applied
    clock = sim.sim_time()
    assert sim.spin(5.0, until=lambda: sim.sim_time() > clock + 0.2)
    static = []  # the static frames again, all of them, stamped by the new scene
    sub = sim.node.create_subscription(TFMessage, "/tf_static", static.append, LATCHED)
    assert sim.spin(10.0, until=lambda: static)
    sim.node.destroy_subscription(sub)
    assert len(static[0].transforms) == len(frames.FrameTree.from_file().static_edges(TABLE_POSE))
    assert _seconds(static[0].transforms[0].header.stamp) >= t_before


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def test_tf_static_and_tf_compose_world_to_wiper_with_every_joint_state(sim):
    """A late subscriber gets /tf_static (latched) and then /tf with each /odom message (odom_rate,
    30 Hz of sim time, the same stamps, each that of a /joint_states message); world -> wiper
    composed from them is where Pinocchio puts the pad for that joint state, and world -> table,
    odom -> base_link are the scene's table and /odom."""
    assert sim.spin(60.0, until=lambda: "/clock" in sim.last)  # the node has been up a while
    static, moving, states, odom = {}, [], {}, {}
    subs = [
        sim.node.create_subscription(TFMessage, "/tf_static", lambda m: static.update(_by_child(m)), LATCHED),
        sim.node.create_subscription(TFMessage, "/tf", moving.append, 100),
        sim.node.create_subscription(
            JointState, "/joint_states", lambda m: states.__setitem__(_seconds(m.header.stamp), m.position), 100
        ),
        sim.node.create_subscription(Odometry, "/odom", lambda m: odom.__setitem__(_seconds(m.header.stamp), m), 100),
    ]
    assert sim.spin(30.0, until=lambda: static and len(moving) > 120), (len(static), len(moving))
    for sub in subs:
        sim.node.destroy_subscription(sub)
    tree = frames.FrameTree.from_file()
    assert set(static) | {ts.child_frame_id for ts in moving[-1].transforms} == set(tree.frames) - {"world"}
    stamps = np.array([_seconds(m.transforms[0].header.stamp) for m in moving])
    assert all(len({_seconds(ts.header.stamp) for ts in m.transforms}) == 1 for m in moving)
    assert np.median(np.diff(stamps)) == pytest.approx(1 / 30, abs=1e-4)
    assert (len(stamps) - 1) / (stamps[-1] - stamps[0]) > 20  # Hz of sim time, as received here
    assert len(states) > 3 * len(moving)  # /joint_states at state_rate, 120 Hz
    assert np.isin(np.round(stamps, 6), np.round(list(states), 6)).mean() > 0.9
    model = robot._pinocchio_model()
    data = model.createData()
    checked = 0
    for msg, t in zip(moving[-100:], stamps[-100:]):
        if t not in states or t not in odom:
            continue
        edges = {**static, **_by_child(msg)}
        pin.framesForwardKinematics(model, data, np.array(states[t]))
        T_world_wiper = frames.to_matrix(*frames.lookup(edges, "world", "wiper"))
        np.testing.assert_allclose(T_world_wiper, data.oMf[model.getFrameId("wiper")].homogeneous, atol=1e-9)
        pose = odom[t].pose.pose
        yaw = 2 * math.atan2(pose.orientation.z, pose.orientation.w)
        T_odom_base = frames.to_matrix(*frames.lookup(edges, "odom", "base_link"))
        np.testing.assert_allclose(T_odom_base, robot.T_world_base(pose.position.x, pose.position.y, yaw), atol=1e-9)
        checked += 1
    assert checked > 50
    np.testing.assert_allclose(frames.to_matrix(*frames.lookup(static, "world", "table")), T_world_table(TABLE_POSE))


def _by_child(msg: TFMessage) -> dict:
    return {child: (parent, t, q) for parent, child, t, q in tf_edges(msg)}


def test_robot_description_reaches_a_late_subscriber(sim):
    assert sim.spin(60.0, until=lambda: "/clock" in sim.last)
    got = []
    sub = sim.node.create_subscription(String, "/robot_description", got.append, LATCHED)
    assert sim.spin(10.0, until=lambda: got)
    sim.node.destroy_subscription(sub)
    assert got[0].data == Path(robot.urdf_path()).read_text()


def test_the_ros2_command_echoes_tf_and_tf_static(sim):
    assert sim.spin(60.0, until=lambda: "/clock" in sim.last)
    ros2 = str(Path(sys.executable).with_name("ros2"))
    env = rosenv.child_env()
    for topic, child in (("/tf_static", "wiper"), ("/tf", "arm_link_7")):
        out = subprocess.run(
            [ros2, "topic", "echo", "--once", topic], env=env, capture_output=True, text=True, timeout=60
        )
        assert out.returncode == 0, out.stderr
        assert f"child_frame_id: {child}" in out.stdout and "rotation:" in out.stdout, out.stdout[:2000]


def test_sigint_stops_it_cleanly(sim):
    assert sim.spin(60.0, until=lambda: "/clock" in sim.last)
    sim.proc.send_signal(signal.SIGINT)
    rc = sim.proc.wait(timeout=20)
    text = sim.log.read_text()
    assert rc == 0 and "Traceback" not in text, f"exit code {rc}:\n{text[-3000:]}"


def test_command_conversions_replace_named_joints_and_refuse_mismatches():
    from wipe_sim.node import arm_targets, to_stamp, twist_to_unicycle

    current = np.arange(7, dtype=float)
    q = arm_targets(JointState(name=["arm_joint_3", "arm_joint_1"], position=[9.0, 8.0]), current)
    np.testing.assert_array_equal(q, [8.0, 1, 9.0, 3, 4, 5, 6])
    for bad in (
        JointState(name=[], position=[]),
        JointState(name=["arm_joint_1", "arm_joint_1"], position=[0, 0]),
        JointState(name=["arm_joint_1"], position=[0.0], velocity=[0.0, 1.0]),
        JointState(name=["arm_joint_1"], position=[0.0], velocity=[float("inf")]),
    ):
        with pytest.raises(ValueError):
            arm_targets(bad, current)
    twist = Twist()
    twist.linear.x, twist.angular.z = 0.2, -0.3
    assert twist_to_unicycle(twist) == (0.2, -0.3)
    twist.angular.x = 0.1
    with pytest.raises(ValueError, match="angular.x"):
        twist_to_unicycle(twist)
    stamp = to_stamp(2.9999999999)
    assert (stamp.sec, stamp.nanosec) == (2, 999_999_999)


def test_a_scene_it_cannot_build_is_refused_at_start_and_sigterm_ends_it_cleanly(tmp_path):
    bad = subprocess.run(
        [sys.executable, "-m", "wipe_sim.node", "--ros-args", "-p", "chairs:=[1.0,2.0]"],
        env=rosenv.child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "cannot build the scene: chairs needs 3 numbers" in bad.stdout + bad.stderr
    log = tmp_path / "sim.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wipe_sim.node", "--ros-args", "-p", "n_particles:=10"],
            env=rosenv.child_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    deadline = time.monotonic() + 60
    while "wipe_sim ready" not in log.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 0
    assert "Traceback" not in log.read_text()
