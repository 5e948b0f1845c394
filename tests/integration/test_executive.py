"""The executive in its own process against fake perception, planner, optimizer and controller in
the test process: the observe -> plan -> optimize -> execute loop, its stopping rule, and its
errors (unknown task, a failing planner), after which it keeps serving."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from fake_world import FakeWorld, send, start_executive  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402

from wipe_msgs.action import WipeTable  # noqa: E402
from wipe_planner import mission  # noqa: E402
from wipe_planner.loop import Wipe  # noqa: E402


@pytest.fixture(scope="module")
def graph():
    proc = start_executive()
    rclpy.init()
    node = rclpy.create_node("fake_world")
    world = FakeWorld(node, blobs=3)
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    client = ActionClient(node, WipeTable, "/wipe_table")
    assert client.wait_for_server(timeout_sec=30.0), "executive did not come up"
    yield world, client
    executor.shutdown()
    world.server.destroy()  # node.destroy_node() leaves an action server in the graph
    node.destroy_node()
    rclpy.try_shutdown()
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    assert "Traceback" not in out, out


def test_unknown_task_is_refused_with_a_message(graph):
    _, client = graph
    result, _ = send(client, "windows")
    assert not result.success and "unknown task" in result.message


def test_planner_failure_aborts_with_its_reason(graph):
    world, client = graph
    world.fail_planner = True
    try:
        result, _ = send(client, "spills")
    finally:
        world.fail_planner = False
    assert not result.success and "policy exploded" in result.message
    assert world.executed == []


def test_wipes_until_clean(graph):
    world, client = graph
    clears = world.map_clears
    result, feedback = send(client, "spills", max_wipes=10)
    assert result.success, result.message
    assert world.map_clears == clears + 1  # perception's memory of earlier dirt was cleared first
    assert result.wipes_used == 3 == len(world.executed)
    # shortened once each: the last 60 % ends out of reach (x > 0.47 m), the first 60 % runs
    assert [w.length for w in world.executed] == pytest.approx([0.2 * 0.6] * 3)
    assert result.final_dirty_pixels == 0
    stages = [f.stage for f in feedback]
    assert stages[:4] == ["observe", "plan", "optimize", "execute"]
    assert stages.count("execute") == 3
    remaining = [f.dirt_remaining for f in feedback if f.stage == "observe"]
    assert remaining == sorted(remaining, reverse=True) and remaining[-1] == 0


def test_a_stopped_wipe_is_counted_and_the_loop_goes_on(graph):
    world, client = graph
    world.executed.clear()
    world.mask[:] = 0
    world.mask[10:14, 20:30] = 255
    world.abort_executions = 1
    result, feedback = send(client, "spills", max_wipes=10)
    assert result.success, result.message
    assert result.wipes_used == 2 and world.executed[0] is None and world.executed[1] is not None
    assert "1 failed along the way" in result.message and "31.0 N exceeds" in result.message


def test_wipes_failing_in_a_row_abort_the_goal(graph):
    world, client = graph
    world.executed.clear()
    world.mask[10:14, 20:30] = 255
    world.abort_executions = 10
    try:
        result, _ = send(client, "spills", max_wipes=10)
    finally:
        world.abort_executions = 0
    assert not result.success and "3 wipes failed in a row" in result.message
    assert result.wipes_used == 3 == len(world.executed)


def test_a_refused_policy_wipe_falls_back_to_the_greedy_heuristic(graph):
    from wipe_sim.baselines import GreedyBaseline
    from wipe_sim.sde import SDEParams

    world, client = graph
    world.executed.clear()
    world.mask[:] = 0
    world.mask[10:14, 20:30] = 255
    expected = GreedyBaseline(SDEParams.spills()).act(world.mask.copy())
    world.refuse_policy_wipes = True
    try:
        result, _ = send(client, "spills", max_wipes=1)
    finally:
        world.refuse_policy_wipes = False
    assert result.wipes_used == 1, result.message
    (wipe,) = world.executed
    assert wipe.theta == pytest.approx(expected[2], abs=1e-6)
    assert wipe.length == pytest.approx(0.35 * expected[3], abs=1e-6)  # the optimizer's length limit, shortened
    full = Wipe(*expected).ends()
    part = Wipe(wipe.x, wipe.y, wipe.theta, wipe.length).ends()
    assert min(np.linalg.norm(part[k] - full[k]) for k in (0, 1)) < 1e-6  # its first or its last part


def test_a_stale_input_refuses_the_wipe_and_reads_stale_on_diagnostics(graph):
    """/perception/obstacles stops: the next goal is refused before any wipe, naming the input and
    its age, and the executive's /diagnostics turns STALE naming it; once it is back, wipes start again."""
    from diagnostic_msgs.msg import DiagnosticArray

    world, client = graph
    reports = []
    sub = world.node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 10)
    world.executed.clear()
    world.mask[:] = 0
    world.mask[10:14, 20:30] = 255
    world.publishing["/perception/obstacles"] = False
    try:
        time.sleep(3.5)  # the executive's max_obstacle_age is 3 s
        result, _ = send(client, "spills", max_wipes=1)
        assert not result.success and world.executed == []
        why = re.search(r"/perception/obstacles is ([\d.]+) s old \(at most 3 s, max_obstacle_age\)", result.message)
        assert result.message.startswith("refusing to start wipe 1 on stale inputs") and why, result.message
        assert 3.0 < float(why.group(1)) < 30.0
        deadline = time.monotonic() + 5.0
        while not any(stale_executive(r) for r in reports) and time.monotonic() < deadline:
            time.sleep(0.1)
        status = next(s for r in reports if (s := stale_executive(r)))
        values = {kv.key: kv.value for kv in status.values}
        # /joint_states flows (FakeWorld publishes at 20 Hz); under CI's load its callbacks can stall for ~1 s
        assert float(values["/perception/obstacles age (s)"]) > 3.0 and float(values["/joint_states age (s)"]) < 2.0
        assert 5.0 < float(values["/joint_states rate (Hz)"]) < 30.0
    finally:
        world.publishing["/perception/obstacles"] = True
        world.node.destroy_subscription(sub)
    time.sleep(0.5)
    result, _ = send(client, "spills", max_wipes=1)
    assert result.wipes_used == 1, result.message


def stale_executive(report):
    """The executive's status in a DiagnosticArray when it is STALE naming /perception/obstacles, else None."""
    for status in report.status:
        if status.name == "wipe_executive" and status.level[0] == 3 and "/perception/obstacles" in status.message:
            return status
    return None


def test_clean_criterion():
    crit = mission.CleanCriterion(crumbs_done_error=0.02)
    mask = np.zeros((64, 64), np.uint8)
    mask[30:34, 30:34] = 255  # a pile at the centre
    assert crit.done("crumbs", mask, (1.0, 1.0)) and not crit.done("spills", mask, (1.0, 1.0))
    assert mission.crumbs_error(mask, (1.0, 1.0)) < 1e-3
    mask[0:4, 0:4] = 255  # as many crumbs in a corner: half the pixels 0.66 m from the centre
    assert mission.crumbs_error(mask, (1.0, 1.0)) == pytest.approx(0.5 * 2 * (0.5 - 2 / 64) ** 2, rel=0.05)
    assert not crit.done("crumbs", mask, (1.0, 1.0))
