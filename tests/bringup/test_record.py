"""Recording to MCAP and replaying: the writer's files decode with mcap_ros2 to the messages
written, in rosbag2's schema format; a live recorder catches every topic and >= 99 % of what a
subscriber counted; a replay puts the recorded bytes back onto a graph."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message

from bringup import record, replay


def _messages():
    from geometry_msgs.msg import Pose, Vector3
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import String

    from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction

    image = Image(height=2, width=3, encoding="mono8", step=3, data=bytes(range(6)))
    image.header.frame_id = "camera"
    image.header.stamp.sec, image.header.stamp.nanosec = 12, 345
    box = ObstacleBox(id="chair_1", pose=Pose(), size=Vector3(x=0.4, y=0.5, z=0.9))
    box.pose.position.x, box.pose.orientation.w = 1.5, 1.0
    return {
        "/camera/color/image_raw": ("sensor_msgs/msg/Image", image),
        "/joint_states": ("sensor_msgs/msg/JointState", JointState(name=["a", "b"], position=[0.1, -2.0])),
        "/perception/obstacles": ("wipe_msgs/msg/ObstacleArray", ObstacleArray(boxes=[box, ObstacleBox(id="bin")])),
        "/planner/wipe": ("wipe_msgs/msg/WipeAction", WipeAction(x=0.2, y=0.3, theta=1.0, length=0.5)),
        "/clock": ("rosgraph_msgs/msg/Clock", Clock()),
        "/sim/truth_summary": ("std_msgs/msg/String", String(data='{"t": 1.5}')),
    }


def test_the_writer_round_trips_messages_of_several_types_through_mcap_ros2(tmp_path):
    written = _messages()
    writer = record.BagWriter(tmp_path / "run.mcap")
    for i, (topic, (type_name, msg)) in enumerate(written.items()):
        channel = writer.add_topic(topic, type_name, [record.Offer()])
        writer.write(channel, serialize_message(msg), log_time=1_000 + i, publish_time=900 + i)
    writer.close()
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = {c.topic: (s, m, d) for s, c, m, d in reader.iter_decoded_messages()}
    assert set(decoded) == set(written)
    for topic, (type_name, msg) in written.items():
        schema, message, value = decoded[topic]
        assert (schema.name, schema.encoding) == (type_name, "ros2msg")
        assert message.publish_time == message.log_time - 100
        for name in msg.get_fields_and_field_types():
            assert _plain(getattr(value, name)) == _plain(getattr(msg, name)), (topic, name)


def _plain(value):
    """A field of an rclpy message or of an mcap_ros2 decoded one as plain Python values."""
    if hasattr(value, "get_fields_and_field_types"):
        return {k: _plain(getattr(value, k)) for k in value.get_fields_and_field_types()}
    if hasattr(value, "__slots__") and not isinstance(value, (str, bytes)):
        return {k: _plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)) or type(value).__name__ in ("array", "ndarray"):
        return [_plain(v) for v in value]
    return value


def test_a_definition_is_rosbag2s_concatenation_each_dependency_once():
    text = record.full_definition("wipe_msgs/msg/ObstacleArray")
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert blocks[0].startswith("std_msgs/Header header")
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert names == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: wipe_msgs/ObstacleBox",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/Vector3",
    ]


def test_an_actions_feedback_topic_gets_a_definition_from_its_action_file():
    text = record.full_definition("wipe_msgs/action/ExecuteTrajectory_FeedbackMessage")
    assert text.startswith("unique_identifier_msgs/UUID goal_id\nExecuteTrajectory_Feedback feedback\n")
    assert "MSG: wipe_msgs/ExecuteTrajectory_Feedback\n" in text and "float64 force_setpoint" in text
    cls = record.message_class("wipe_msgs/action/ExecuteTrajectory_FeedbackMessage")
    assert cls.__name__ == "ExecuteTrajectory_FeedbackMessage"


@pytest.mark.parametrize("name", ["wipe_msgs/msg/NoSuchThing", "no_such_pkg/msg/X", "wipe_msgs/action/Nope_Feedback"])
def test_an_unknown_type_is_a_clear_error(name):
    with pytest.raises(record.DefinitionNotFound):
        record.full_definition(name)
    with pytest.raises(record.DefinitionNotFound):
        record.message_class(name)


@pytest.mark.parametrize(
    "offers, wanted",
    [
        ([], ("reliable", "volatile")),
        ([record.Offer("reliable", "transient_local")], ("reliable", "transient_local")),
        ([record.Offer("reliable", "transient_local"), record.Offer("reliable", "volatile")], ("reliable", "volatile")),
        ([record.Offer("best_effort", "volatile"), record.Offer("reliable", "volatile")], ("best_effort", "volatile")),
    ],
)
def test_a_subscription_asks_for_what_all_publishers_offer(offers, wanted):
    assert record.request_for(offers) == wanted


def test_offered_qos_reads_back_from_its_yaml():
    offers = [record.Offer("best_effort", "volatile", depth=5), record.Offer("reliable", "transient_local")]
    back = record.offers_from_yaml(record.qos_yaml(offers))
    assert [(o.reliability, o.durability, o.depth) for o in back] == [
        ("best_effort", "volatile", 5),
        ("reliable", "transient_local", 0),
    ]
    # rosbag2 (Jazzy) reads a string history as the version-9 format: every policy a name, every
    # duration {sec, nsec}, all nine keys present.
    import yaml

    for row in yaml.safe_load(record.qos_yaml(offers)):
        assert set(row) == {
            "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions",
        }  # fmt: skip
        assert all(isinstance(row[k], str) for k in ("history", "reliability", "durability", "liveliness"))
        assert row["deadline"] == {"sec": 9223372036, "nsec": 854775807}  # infinite
    assert record.offers_from_yaml("- {history: 1, depth: 1, reliability: 2, durability: 1}")[0] == record.Offer(
        "best_effort", "transient_local", "keep_last", 1
    )


def test_a_file_its_recorder_never_closed_is_read_up_to_where_it_breaks_off(tmp_path):
    from std_msgs.msg import String

    writer = record.BagWriter(tmp_path / "run.mcap", chunk_size=256)
    channel = writer.add_topic("/chatter", "std_msgs/msg/String")
    for i in range(100):
        writer.write(channel, serialize_message(String(data=str(i))), log_time=i * 10_000_000)
    writer._file.flush()  # chunks so far on disk; no summary, no footer (a SIGKILL)
    summary = replay.summarize(tmp_path / "run.mcap")
    assert not summary.complete
    assert 80 <= summary.topics["/chatter"].count < 100
    assert summary.topics["/chatter"].rate_hz == pytest.approx(100.0)
    writer.close()
    assert replay.summarize(tmp_path / "run.mcap").complete


# --- live: a recorder process on a small graph ----------------------------------------------------

PUBLISHERS = """
import sys, time, rclpy
from rclpy.qos import QoSProfile, DurabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("_record_test_publishers")
latched = node.create_publisher(String, "/latched", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
latched.publish(String(data="description"))
chatter = node.create_publisher(String, "/chatter", 10)
camera = node.create_publisher(Image, "/camera", qos_profile_sensor_data)
print("up", flush=True)
i, t0 = 0, time.monotonic()
try:
    while rclpy.ok():
        chatter.publish(String(data=str(i)))
        if i % 5 == 0:
            img = Image(height=120, width=160, encoding="rgb8", step=480, data=bytes(160 * 120 * 3))
            img.header.frame_id = str(i)
            camera.publish(img)
        i += 1
        time.sleep(max(0.0, t0 + i * 0.01 - time.monotonic()))  # 100 Hz, the camera 20 Hz
except KeyboardInterrupt:
    pass
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory, start_node, client_node):
    """Publishers and a recorder: (path of the closed file, {topic: values a subscriber counted})."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from wipe_ros.rosenv import child_env

    path = tmp_path_factory.mktemp("record") / "run.mcap"
    pubs = subprocess.Popen([sys.executable, "-c", PUBLISHERS], env=child_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert pubs.stdout.readline().strip() == "up"
        recorder = start_node("bringup.record_node", merge_output=True, output=str(path), discovery_period=0.5)
        counted = {"/chatter": [], "/camera": []}
        with client_node("_record_test_counter") as (node, executor):
            node.create_subscription(String, "/chatter", lambda m: counted["/chatter"].append(m.data), 100)
            node.create_subscription(
                Image, "/camera", lambda m: counted["/camera"].append(m.header.frame_id), qos_profile_sensor_data
            )

            def recorder_subscribed(topic):
                return any(i.node_name == "wipe_record" for i in node.get_subscriptions_info_by_topic(topic))

            def wait_subscribed(topics):
                end = time.monotonic() + 20.0
                while not all(recorder_subscribed(t) for t in topics):
                    assert time.monotonic() < end, f"the recorder did not subscribe to all of {topics}"
                    assert recorder.poll() is None, recorder.communicate()[0]
                    executor.spin_once(timeout_sec=0.05)

            wait_subscribed(("/chatter", "/camera", "/latched"))
            late = node.create_publisher(String, "/late", 10)  # a topic that appears while recording
            wait_subscribed(("/late",))
            for topic in counted:
                counted[topic].clear()
            counted["/late"] = []
            end = time.monotonic() + 4.0
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
                counted["/late"].append(str(len(counted["/late"])))
                late.publish(String(data=counted["/late"][-1]))
        recorder.send_signal(signal.SIGINT)
        log = recorder.communicate(timeout=15)[0]
        assert recorder.returncode == 0, log
    finally:
        pubs.send_signal(signal.SIGINT)
        try:
            pubs.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            pubs.kill()
            pubs.communicate()
    return path, counted


def test_the_recorder_holds_every_topic_and_99_percent_of_what_a_subscriber_counted(recording):
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    path, counted = recording
    summary = replay.summarize(path)
    assert summary.complete
    assert {"/chatter", "/camera", "/latched", "/rosout", "/parameter_events"} <= set(summary.topics)
    assert summary.topics["/camera"].type == "sensor_msgs/msg/Image"
    recorded = {"/chatter": set(), "/camera": set(), "/latched": set(), "/late": set()}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=list(recorded)):
            if channel.topic == "/camera":
                recorded["/camera"].add(deserialize_message(message.data, Image).header.frame_id)
                assert channel.metadata["offered_qos_profiles"].count("reliability: best_effort") == 1
                assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            else:
                recorded[channel.topic].add(deserialize_message(message.data, String).data)
    assert recorded["/latched"] == {"description"}  # published before the recorder started
    assert recorded["/late"] >= set(counted["/late"]) and len(counted["/late"]) > 20
    for topic in ("/chatter", "/camera"):
        assert len(counted[topic]) >= (300 if topic == "/chatter" else 60), (topic, len(counted[topic]))
        caught = sum(v in recorded[topic] for v in counted[topic])
        assert caught >= 0.99 * len(counted[topic]), (topic, caught, len(counted[topic]))


def test_a_replay_republishes_the_recorded_bytes_with_a_clock(recording, client_node):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from wipe_ros.rosenv import child_env

    path, _ = recording
    with open(path, "rb") as f:
        recorded = [deserialize_message(m.data, String).data for _, _, m in make_reader(f).iter_messages(["/chatter"])]
    got = {"/chatter": [], "/latched": [], "/clock": []}
    with client_node("_replay_test") as (node, executor):
        node.create_subscription(String, "/chatter", lambda m: got["/chatter"].append(m.data), 1000)
        node.create_subscription(
            Clock, "/clock", lambda m: got["/clock"].append(m.clock.sec + 1e-9 * m.clock.nanosec), 100
        )
        play = subprocess.Popen(
            [sys.executable, "-m", "bringup.replay", str(path), "--republish", "--rate", "2", "--delay", "1.5"],
            env=child_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            end = time.monotonic() + 25.0
            while play.poll() is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
                if not got["/latched"] and got["/chatter"]:  # a late joiner still gets the latched message
                    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
                    node.create_subscription(String, "/latched", lambda m: got["/latched"].append(m.data), latched)
                    got["/latched"].append(None)
            for _ in range(20):
                executor.spin_once(timeout_sec=0.05)
        finally:
            if play.poll() is None:
                play.kill()
            log = play.communicate()[0]
    assert play.returncode == 0, log
    assert "/chatter" in log and "std_msgs/msg/String" in log  # the summary printed first
    assert len(got["/chatter"]) >= 0.95 * len(recorded), (len(got["/chatter"]), len(recorded))
    assert set(got["/chatter"]) <= set(recorded)
    assert "description" in got["/latched"]
    # No /clock in the run: made from the log times, 100 Hz of recorded time at twice the speed.
    assert len(got["/clock"]) > 100 and got["/clock"] == sorted(got["/clock"])
    assert got["/clock"][0] > 1.7e9  # wall-clock log times (s since the Unix epoch)


def test_the_demo_records_only_when_asked_the_recorder_first(tmp_path):
    from bringup.demo import node_specs

    assert all(s.name != "wipe_record" for s in node_specs("spills", 0, 1.0, False, {}))
    specs = node_specs("spills", 0, 1.0, False, {"wipe_record": {"exclude": "^/camera"}}, tmp_path / "run.mcap")
    assert specs[0].name == "wipe_record" and specs[0].module == "bringup.record_node"
    assert specs[0].overrides == {"output": str(tmp_path / "run.mcap"), "view_port": 0, "exclude": "^/camera"}
    view = node_specs("spills", 0, 1.0, False, {}, None, 8765)[0]
    assert view.name == "wipe_record" and view.overrides == {"output": "", "view_port": 8765}
    assert view.first and view.ready == [("port", "8765")]  # up, alone, before the rest start


@pytest.mark.parametrize("name, value", [("discovery_period", 0.0), ("exclude", "(")])
def test_a_bad_parameter_is_one_fatal_line_and_exit_code_2(start_node, tmp_path, name, value):
    proc = start_node("bringup.record_node", merge_output=True, output=str(tmp_path / "run.mcap"), **{name: value})
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 2, out
    assert "bad parameter" in out and name in out and "Traceback" not in out


def test_a_best_effort_publisher_joining_a_reliable_topic_is_recorded_too(start_node, client_node, tmp_path):
    """The recorder remakes its subscription best effort (else it would not match the newcomer)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    path = tmp_path / "run.mcap"
    recorder = start_node("bringup.record_node", merge_output=True, output=str(path), discovery_period=0.3)
    with client_node("_record_test_mixed") as (node, executor):

        def recorder_reliability():
            infos = [i for i in node.get_subscriptions_info_by_topic("/mixed") if i.node_name == "wipe_record"]
            return infos[0].qos_profile.reliability if infos else None

        def spin_until(done, what):
            end = time.monotonic() + 20.0
            while not done():
                assert time.monotonic() < end, what
                assert recorder.poll() is None, recorder.communicate()[0]
                executor.spin_once(timeout_sec=0.05)

        reliable = node.create_publisher(String, "/mixed", 10)
        spin_until(lambda: recorder_reliability() == ReliabilityPolicy.RELIABLE, "no reliable subscription")
        reliable.publish(String(data="before"))
        best_effort = node.create_publisher(
            String, "/mixed", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        spin_until(lambda: recorder_reliability() == ReliabilityPolicy.BEST_EFFORT, "not remade best effort")
        spin_until(lambda: best_effort.get_subscription_count() > 0, "the newcomer never matched")
        for i in range(30):
            reliable.publish(String(data=f"r{i}"))
            best_effort.publish(String(data=f"b{i}"))
            executor.spin_once(timeout_sec=0.02)
    recorder.send_signal(signal.SIGINT)
    log = recorder.communicate(timeout=15)[0]
    assert recorder.returncode == 0 and "publishers changed" in log, log
    with open(path, "rb") as f:
        got = {deserialize_message(m.data, String).data for _, _, m in make_reader(f).iter_messages(["/mixed"])}
    assert "before" in got  # taken before the old subscription went
    assert {f"r{i}" for i in range(30)} <= got and {f"b{i}" for i in range(30)} <= got
