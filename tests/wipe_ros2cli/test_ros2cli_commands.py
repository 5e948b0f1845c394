"""The ``ros2`` command as a user runs it: real subprocesses of the venv's ``bin/ros2`` against one
shared test node (tests/wipe_ros2cli/cli_test_node.py) in the test run's own ROS domain."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml

from wipe_ros.rosenv import child_env

sys.path.insert(0, str(Path(__file__).parents[1] / "wipe_msgs"))
from peers import fast_discovery_env, node_process  # noqa: E402

HERE = Path(__file__).parent
ROS2 = str(Path(sys.executable).with_name("ros2"))
MASK_SIZE = 64
DIRTY_PIXELS = 10 * 32  # cli_test_node's mask: rows 10..19, columns 0..31


@pytest.fixture(scope="module")
def test_node():
    """The lines the test node prints after READY (a JSON line per /cli_test/cmd message)."""
    with node_process(HERE / "cli_test_node.py") as (_, lines):
        yield lines


def ros2(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], env=fast_discovery_env(), capture_output=True, text=True, timeout=60)


def _ok(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, f"{' '.join(result.args[1:])} failed: {result.stderr}"
    return result.stdout


def _fails(result: subprocess.CompletedProcess, rc: int) -> str:
    """A command that must fail: exit ``rc``, one line on stderr, no traceback; return that line."""
    assert result.returncode == rc, (result.args, result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr + result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def ok(*args: str) -> str:
    return _ok(ros2(*args))


def fails(*args: str, rc: int = 1) -> str:
    return _fails(ros2(*args), rc)


def _concurrently(commands) -> list[subprocess.CompletedProcess]:
    # Each command is a fresh DDS participant that mostly waits for discovery: run them side by side.
    with ThreadPoolExecutor(max_workers=len(commands)) as pool:
        return list(pool.map(lambda args: ros2(*args), commands))


def oks(*commands: tuple[str, ...]) -> list[str]:
    """The outputs of independent commands run at once, each of which must succeed."""
    return [_ok(r) for r in _concurrently(commands)]


def all_fail(cases: dict[tuple[str, ...], str], rc: int = 1) -> None:
    """Independent failing commands run at once: each gives its one-line error containing the text."""
    for (args, expected), result in zip(cases.items(), _concurrently(list(cases))):
        line = _fails(result, rc)
        assert expected in line, (args, line)


def documents(text: str) -> list:
    """The YAML documents printed by echo, split at ros2cli's '---' separators."""
    assert text.endswith("---\n"), text
    return [yaml.safe_load(doc) for doc in text.split("---\n")[:-1]]


# --- listing ----------------------------------------------------------------------------------------


def test_listings(test_node):
    nodes, all_nodes, topics, hidden_topics, services, actions = oks(
        ("node", "list"),
        ("node", "list", "--all"),
        ("topic", "list", "-t"),
        ("topic", "list", "--include-hidden-topics"),
        ("service", "list", "-t"),
        ("action", "list", "-t"),
    )
    nodes, all_nodes = nodes.split(), all_nodes.split()
    assert "/cli_test_node" in nodes and not any(name.startswith("/_") for name in nodes)
    assert any(name.startswith("/_ros2cli_") for name in all_nodes)  # the CLI's own node, hidden
    topics = topics.splitlines()
    for line in (
        "/cli_test/chatter [std_msgs/msg/String]",
        "/cli_test/mask [sensor_msgs/msg/Image]",
        "/cli_test/cmd [geometry_msgs/msg/Twist]",
        "/rosout [rcl_interfaces/msg/Log]",
    ):
        assert line in topics
    assert not any("/_action/" in line for line in topics)  # an action's topics are hidden
    assert "/cli_test/wipe_table/_action/feedback" in hidden_topics.split()
    services = services.splitlines()
    assert "/cli_test/plan_wipe [wipe_msgs/srv/PlanWipe]" in services
    assert "/cli_test_node/get_parameters [rcl_interfaces/srv/GetParameters]" in services
    assert not any("/_action/" in line for line in services)
    assert "/cli_test/wipe_table [wipe_msgs/action/WipeTable]" in actions.splitlines()


def test_lookups(test_node):
    node_info, topic_info, verbose, service_type, found, action_info = oks(
        ("node", "info", "/cli_test_node"),
        ("topic", "info", "/cli_test/chatter"),
        ("topic", "info", "-v", "cli_test/cmd"),  # a relative name resolves to /cli_test/cmd
        ("service", "type", "/cli_test/plan_wipe"),
        ("service", "find", "wipe_msgs/srv/PlanWipe", "--spin-time", "3.5"),
        ("action", "info", "/cli_test/wipe_table"),
    )
    assert node_info.startswith("/cli_test_node\n")
    for line in (
        "    /cli_test/cmd: geometry_msgs/msg/Twist",
        "    /cli_test/chatter: std_msgs/msg/String",
        "    /cli_test/plan_wipe: wipe_msgs/srv/PlanWipe",
        "    /cli_test/wipe_table: wipe_msgs/action/WipeTable",
    ):
        assert line in node_info.splitlines()
    assert topic_info.splitlines() == ["Type: std_msgs/msg/String", "Publisher count: 1", "Subscription count: 0"]
    assert "Subscription count: 1" in verbose and "Publisher count: 0" in verbose
    assert "Node name: cli_test_node" in verbose and "Endpoint type: SUBSCRIPTION" in verbose
    assert "Reliability: RELIABLE" in verbose
    assert service_type == "wipe_msgs/srv/PlanWipe\n"
    assert "/cli_test/plan_wipe" in found.split()
    assert action_info.splitlines() == [
        "Action: /cli_test/wipe_table",
        "Action clients: 0",
        "Action servers: 1",
        "    /cli_test_node",
    ]


def test_lookup_errors(test_node):
    all_fail(
        {
            ("node", "info", "/no_such_node"): "unknown node '/no_such_node'",
            ("topic", "info", "/nope"): "unknown topic '/nope'",
            ("service", "type", "/nope"): "unknown service '/nope'",
            ("action", "info", "/nope"): "unknown action '/nope'",
        }
    )


# --- echo and hz ------------------------------------------------------------------------------------


def test_echo(test_node):
    chatter, short, full, frame_id, width = oks(
        ("topic", "echo", "--once", "/cli_test/chatter"),  # the type from the graph
        ("topic", "echo", "--once", "/cli_test/mask", "sensor_msgs/msg/Image"),
        ("topic", "echo", "--once", "--full-length", "/cli_test/mask"),
        ("topic", "echo", "--once", "--field", "header.frame_id", "/cli_test/mask"),
        ("topic", "echo", "--once", "--field", "width", "/cli_test/mask"),
    )
    (msg,) = documents(chatter)
    assert msg["data"].startswith("hello ")
    (short,) = documents(short)  # a large array prints as a summary unless --full-length
    assert short["data"] == f"<sequence type: uint8, length: {MASK_SIZE * MASK_SIZE}>"
    assert (short["width"], short["height"], short["encoding"]) == (MASK_SIZE, MASK_SIZE, "mono8")
    assert short["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "table"}
    (full,) = documents(full)
    assert len(full["data"]) == MASK_SIZE * MASK_SIZE and full["data"].count(255) == DIRTY_PIXELS
    assert documents(frame_id) == ["table"] and documents(width) == [MASK_SIZE]


def test_echo_errors(test_node):
    all_fail(
        {
            ("topic", "echo", "--field", "header.nope", "/cli_test/mask"): "has no field 'nope'",
            ("topic", "echo", "--field", "nope", "/cli_test/mask", "sensor_msgs/msg/Image"): "has no field 'nope'",
            ("topic", "echo", "/cli_test/mask", "sensor_msgs/msg/Imag"): "unknown msg type",
            (
                "topic",
                "echo",
                "/cli_test/mask",
                "std_msgs/String",
            ): "carries sensor_msgs/msg/Image, not std_msgs/msg/String",
            ("topic", "echo", "--timeout", "1", "/nope"): "no publisher on '/nope' within 1 s",
            ("topic", "echo", "/bad name"): "invalid name",
        }
    )


def test_hz_reports_the_publishing_rate(test_node):
    out = ok("topic", "hz", "/cli_test/chatter", "--count", "1").splitlines()
    assert out[0].startswith("average rate: ") and out[1].startswith("\tmin: ")
    assert 10.0 < float(out[0].split()[-1]) < 30.0  # published at 20 Hz; a loaded CI machine jitters


# --- pub --------------------------------------------------------------------------------------------


def test_pub_once_is_received(test_node):
    out = ok(
        "topic", "pub", "--once", "/cli_test/cmd", "geometry_msgs/msg/Twist", "{linear: {x: 0.25}, angular: {z: -0.5}}"
    )
    assert "publishing #1: {linear: {x: 0.25, y: 0.0, z: 0.0}, angular: {x: 0.0, y: 0.0, z: -0.5}}" in out
    assert json.loads(test_node.get(timeout=10)) == {"linear_x": 0.25, "angular_z": -0.5}


def test_pub_rejects_bad_values_before_publishing():
    pub = ("topic", "pub", "--once", "/cli_test/cmd", "geometry_msgs/msg/Twist")
    all_fail(
        {
            (*pub, "{linear: {x: 1"): "invalid YAML",
            (*pub, "{linear: {q: 1}}"): "'linear.q' is not a field of geometry_msgs/msg/Vector3",
            (*pub, "{linear: {x: fast}}"): "field 'linear.x': expected a number, got 'fast'",
            (*pub, "{linear: 3}"): "field 'linear': expected a mapping of geometry_msgs/msg/Vector3 fields",
        }
    )


def test_wrong_arguments_give_a_usage_error():
    all_fail(
        {
            ("topic", "pub", "/cli_test/cmd"): "required",
            ("topic", "publish"): "invalid choice",
            ("topic", "pub", "-r", "fast", "/x", "std_msgs/msg/String"): "invalid float value",
        },
        rc=2,
    )


# --- service call -----------------------------------------------------------------------------------


def _mask_yaml(width: int, dirty: int) -> str:
    data = [255] * dirty + [0] * (width * MASK_SIZE - dirty)
    return yaml.safe_dump(
        {
            "mask": {"height": MASK_SIZE, "width": width, "encoding": "mono8", "step": width, "data": data},
            "task": "spills",
        },
        default_flow_style=True,
        width=1 << 20,
    )


def test_service_call(test_node):
    good, bad = oks(
        ("service", "call", "/cli_test/plan_wipe", "wipe_msgs/srv/PlanWipe", _mask_yaml(MASK_SIZE, 1024)),
        ("service", "call", "/cli_test/plan_wipe", "wipe_msgs/srv/PlanWipe", _mask_yaml(32, 0)),
    )
    assert "requester: making request: {mask: {" in good and "data: '<sequence type: uint8, length: 4096>'" in good
    assert yaml.safe_load(good.split("response:\n", 1)[1]) == {
        "success": True,
        "message": "planned for spills",
        "wipe": {"x": 0.25, "y": 6.0, "theta": 0.5, "length": 0.3},
    }
    response = yaml.safe_load(bad.split("response:\n", 1)[1])  # the server's own error, and it keeps serving
    assert response["success"] is False and response["message"] == "mask must be 64x64 mono8, got 32x64 'mono8'"


def test_service_call_errors(test_node):
    call = ("service", "call", "/cli_test/plan_wipe")
    all_fail(
        {
            (*call, "wipe_msgs/srv/PlanWipe", "{task: [unclosed"): "invalid YAML",
            (
                *call,
                "wipe_msgs/srv/PlanWipe",
                "{tsk: crumbs}",
            ): "'tsk' is not a field of wipe_msgs/srv/PlanWipe_Request",
            (
                *call,
                "wipe_msgs/srv/PlanWipe",
                "{mask: {height: -1}}",
            ): "field 'mask.height': expected an integer in [0, 4294967295]",
            (*call, "wipe_msgs/srv/NoSuch"): "unknown srv type 'wipe_msgs/srv/NoSuch'",
            (*call, "wipe_msgs/msg/WipeAction"): "is a msg type, but a srv type is needed",
            (*call, "std_srvs/srv/Trigger"): "has type wipe_msgs/srv/PlanWipe, not std_srvs/srv/Trigger",
            (
                "service",
                "call",
                "/absent",
                "std_srvs/srv/Trigger",
                "--timeout",
                "1",
            ): "service '/absent' is not available after 1 s",
        }
    )


# --- actions ----------------------------------------------------------------------------------------


def test_send_goal_with_feedback(test_node):
    out = ok(
        "action",
        "send_goal",
        "--feedback",
        "/cli_test/wipe_table",
        "wipe_msgs/action/WipeTable",
        "{task: crumbs, max_wipes: 3}",
    )
    assert "Goal accepted with ID: " in out
    feedback = [yaml.safe_load(block.split("\n\n")[0]) for block in out.split("Feedback:\n")[1:]]
    assert [(f["wipe_index"], f["dirt_remaining"]) for f in feedback] == [(1, 90), (2, 80), (3, 70)]
    result = yaml.safe_load(out.split("Result:\n", 1)[1].split("\n\n")[0])
    assert result["success"] is True and result["wipes_used"] == 3 and result["message"] == "wiped for crumbs"
    assert out.rstrip().endswith("Goal finished with status: SUCCEEDED")


def test_ctrl_c_cancels_the_goal(test_node):
    proc = subprocess.Popen(
        [
            ROS2,
            "action",
            "send_goal",
            "--feedback",
            "/cli_test/wipe_table",
            "wipe_msgs/action/WipeTable",
            "{task: spills, max_wipes: 1000}",
        ],
        env=fast_discovery_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for line in proc.stdout:  # until the goal runs
            if line.startswith("Feedback:"):
                break
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 1 and "Traceback" not in err  # 1: the goal did not succeed
    assert "Canceling goal..." in err
    assert yaml.safe_load(out.split("Result:\n", 1)[1].split("\n\n")[0])["message"] == "canceled"
    assert out.rstrip().endswith("Goal finished with status: CANCELED")


def test_send_goal_errors(test_node):
    send = ("action", "send_goal", "/cli_test/wipe_table")
    all_fail(
        {
            (*send, "wipe_msgs/action/WipeTable", "{task: dishes, max_wipes: 1}"): "rejected",
            (
                *send,
                "wipe_msgs/action/ExecuteTrajectory",
            ): "has type wipe_msgs/action/WipeTable, not wipe_msgs/action/ExecuteTrajectory",
            (
                "action",
                "send_goal",
                "--timeout",
                "1",
                "/absent",
                "wipe_msgs/action/WipeTable",
            ): "'/absent' is not available after 1 s",
            (*send, "wipe_msgs/WipeTable", "{max_wipes: many}"): "expected an integer",
        }
    )


# --- parameters -------------------------------------------------------------------------------------


def test_param(test_node):
    names, limits, described, dumped, set_ = oks(
        ("param", "list", "/cli_test_node"),
        ("param", "get", "/cli_test_node", "limits"),
        ("param", "describe", "/cli_test_node", "gain"),
        ("param", "dump", "/cli_test_node"),
        ("param", "set", "/cli_test_node", "label", "mop"),
    )
    assert {"gain", "label", "limits", "use_sim_time"} <= set(names.split())
    assert limits == "Integer values are: [1, 2, 3]\n"
    assert "Type: double" in described and "Description: a double to get and set" in described
    assert yaml.safe_load(dumped)["/cli_test_node"]["ros__parameters"]["gain"] == 0.5
    assert set_ == "Set parameter successful\n"
    assert ok("param", "get", "/cli_test_node", "label") == "String value is: mop\n"
    all_fail(
        {
            ("param", "set", "/cli_test_node", "gain", "loud"): "expected 'Type.DOUBLE'",
            ("param", "get", "/cli_test_node", "nope"): "not set",
            ("param", "get", "/absent_node", "x", "--timeout", "1"): "does not answer",
        }
    )


# --- interfaces -------------------------------------------------------------------------------------


def test_interface_show_expands_nested_types():
    text = ok("interface", "show", "wipe_msgs/srv/PlanWipe")
    share = Path(sys.prefix, "share", "wipe_msgs", "srv", "PlanWipe.srv").read_text()
    top_level = [line for line in text.splitlines() if not line.startswith("\t")]
    assert top_level == share.rstrip("\n").splitlines()  # the file itself, comments kept
    assert "\tuint32 height" in text.splitlines() and "\tfloat64 theta" in text.splitlines()
    assert "\t\tbuiltin_interfaces/Time stamp" in text.splitlines()


def test_interface_list_and_errors():
    listed, package = oks(("interface", "list"), ("interface", "package", "wipe_msgs"))
    for name in (
        "wipe_msgs/msg/WipeAction",
        "wipe_msgs/msg/ObstacleArray",
        "wipe_msgs/srv/PlanTrajectory",
        "wipe_msgs/action/ExecuteTrajectory",
        "sensor_msgs/msg/Image",
        "std_srvs/srv/Trigger",
    ):
        assert name in listed.split()
    assert package.split() == [
        "wipe_msgs/action/ExecuteTrajectory",
        "wipe_msgs/action/WipeTable",
        "wipe_msgs/msg/ObstacleArray",
        "wipe_msgs/msg/ObstacleBox",
        "wipe_msgs/msg/WipeAction",
        "wipe_msgs/srv/PlanTrajectory",
        "wipe_msgs/srv/PlanWipe",
    ]
    all_fail(
        {
            ("interface", "show", "wipe_msgs/msg/Nope"): "unknown interface 'wipe_msgs/msg/Nope'",
            ("interface", "show", "wipe_msgs"): "invalid type name",
        }
    )


def test_no_ros_is_needed_for_help():
    env = {k: v for k, v in child_env().items() if not k.startswith(("ROS_", "AMENT_"))}
    result = subprocess.run([ROS2, "topic", "echo", "--help"], env=env, capture_output=True, text=True, timeout=30)
    assert result.returncode == 0 and "--full-length" in result.stdout and "<sequence type: uint8" in result.stdout
