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
    spec = NodeSpec(
        "wipe_executive",
        "wipe_planner.executive",
        [("action", "/wipe_table")],
        overrides={"use_sim_time": False, "max_wipes": 3},
    )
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
    spec = NodeSpec(
        "sleeper", "wipe_planner.executive", [("service", "/not/offered")], overrides={"use_sim_time": False}
    )
    sup = Supervisor([spec], tmp_path, GraphProbe(probe))
    with pytest.raises(TimeoutError, match="/not/offered"):
        sup.start_all(timeout=3.0, spin=spin(probe))
    sup.stop_all()
    assert not sup.procs


def test_a_client_alone_does_not_make_a_service_look_ready(probe):
    from std_srvs.srv import Trigger

    client_node = rclpy.create_node("_lonely_client")
    client_node.create_client(Trigger, "/only/a/client")
    try:
        deadline = 20
        while deadline and "/only/a/client" not in [n for n, _ in probe.get_service_names_and_types()]:
            rclpy.spin_once(probe, timeout_sec=0.1)
            deadline -= 1
        assert not GraphProbe(probe).present("service", "/only/a/client")
        client_node.create_service(Trigger, "/only/a/client", lambda req, resp: resp)
        for _ in range(50):
            if GraphProbe(probe).present("service", "/only/a/client"):
                break
            rclpy.spin_once(probe, timeout_sec=0.1)
        assert GraphProbe(probe).present("service", "/only/a/client")
    finally:
        client_node.destroy_node()


def test_cpu_shares_read_each_node_process_time(tmp_path):
    """A process that spins for its whole life uses about one core; one that sleeps, about none."""
    import subprocess
    import sys
    import time

    from bringup.supervisor import Supervisor

    sup = Supervisor([], tmp_path, probe=None, env={})
    busy = "import time\nt = time.monotonic()\nwhile time.monotonic() - t < 5: pass"
    for name, code in (("busy", busy), ("idle", "import time; time.sleep(5)")):
        sup.procs[name] = subprocess.Popen([sys.executable, "-c", code])
        sup._started[name] = time.monotonic()
    time.sleep(1.5)
    shares = sup.cpu_shares()
    for proc in sup.procs.values():
        proc.kill()
        proc.wait()
    assert shares["busy"] > 0.25 and shares["idle"] < 0.1, shares  # busy: ~0.9 idle, ~0.5 with 2 cores loaded
