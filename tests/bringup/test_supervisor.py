"""Process supervision: a node starts, is seen ready in the graph, and stops cleanly on SIGINT;
a node that dies or never becomes ready is reported with its log."""

from __future__ import annotations


import pytest

rclpy = pytest.importorskip("rclpy")

from bringup.supervisor import GraphProbe, NodeDied, NodeSpec, Supervisor  # noqa: E402


@pytest.fixture(scope="module")
def probe():
    rclpy.init()
    node = rclpy.create_node("_supervisor_test_probe")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def spin(node):
    return lambda t: rclpy.spin_once(node, timeout_sec=t)


def test_start_ready_and_clean_stop(probe, tmp_path):
    spec = NodeSpec("wipe_executive", "wipe_planner.executive", [("action", "/wipe_table")],
                    overrides={"use_sim_time": False, "max_wipes": 3})
    assert spec.command()[-4:] == ["-p", "use_sim_time:=false", "-p", "max_wipes:=3"]
    sup = Supervisor([spec], tmp_path, GraphProbe(probe))
    try:
        sup.start_all(timeout=30.0, spin=spin(probe))
        sup.check_alive()
    finally:
        codes = sup.stop_all()
    assert codes == {"wipe_executive": 0}, sup.tail("wipe_executive")
    assert "Traceback" not in (tmp_path / "wipe_executive.log").read_text()


def test_dead_node_is_reported_with_its_log(probe, tmp_path):
    spec = NodeSpec("broken", "wipe_planner.no_such_module", [("service", "/never")])
    sup = Supervisor([spec], tmp_path, GraphProbe(probe))
    with pytest.raises(NodeDied, match="No module named"):
        sup.start_all(timeout=30.0, spin=spin(probe))
    sup.stop_all()


def test_never_ready_times_out(probe, tmp_path):
    spec = NodeSpec("sleeper", "wipe_planner.executive", [("service", "/not/offered")],
                    overrides={"use_sim_time": False})
    sup = Supervisor([spec], tmp_path, GraphProbe(probe))
    with pytest.raises(TimeoutError, match="/not/offered"):
        sup.start_all(timeout=3.0, spin=spin(probe))
    assert sup.stop_all() == {"sleeper": 0}
