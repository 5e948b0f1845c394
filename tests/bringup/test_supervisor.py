"""Process supervision: a node starts, is seen ready in the graph, and stops cleanly on SIGINT;
a node that dies or never becomes ready is reported with its log."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from bringup.supervisor import REPO, GraphProbe, NodeDied, NodeSpec, Supervisor, exiting  # noqa: E402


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


#: Linux's exit(2) syscall number: ends the calling thread alone (Python's exits end the whole process).
SYS_EXIT = {"x86_64": 60, "aarch64": 93}.get(os.uname().machine)


@pytest.mark.skipif(not sys.platform.startswith("linux") or SYS_EXIT is None, reason="Linux x86_64 or aarch64")
def test_a_node_that_began_to_exit_is_dead_before_it_can_be_reaped(tmp_path):
    """A process exits in the kernel before it can be reaped (a killed one frees its memory first,
    ~0.1 s per GB): its main thread ends while another thread lives on, so it cannot be reaped yet,
    and the supervisor counts it dead."""

    class Half(NodeSpec):
        def command(self):
            code = (
                "import ctypes, threading, time\n"
                "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
                f"ctypes.CDLL(None).syscall({SYS_EXIT}, 0)\n"
            )
            return [sys.executable, "-c", code]

    class Sleeper(NodeSpec):
        def command(self):
            return [sys.executable, "-c", "import time; time.sleep(30)"]

    sup = Supervisor([Sleeper("alive", ""), Half("half", "")], tmp_path, probe=None, env={})
    sup.start_all(timeout=10.0)
    try:
        deadline = time.monotonic() + 10.0
        while not exiting(sup.procs["half"].pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sup.procs["half"].poll() is None  # not reapable: its other thread runs
        assert sup.dead("half") and not sup.dead("alive") and not exiting(sup.procs["alive"].pid)
        with pytest.raises(NodeDied, match="half is exiting"):
            sup.check_alive()
    finally:
        sup.stop_all(grace=2.0)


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
    """A process that spins for its whole life uses about one core, as does one that sleeps while a
    process it started spins (trajopt's solver); one that sleeps, about none."""
    sup = Supervisor([], tmp_path, probe=None, env={})
    busy = "import time\nt = time.monotonic()\nwhile time.monotonic() - t < 5: pass"
    parent = f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {busy!r}]); time.sleep(5)"
    for name, code in (("busy", busy), ("parent", parent), ("idle", "import time; time.sleep(5)")):
        sup.procs[name] = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
        sup._started[name] = time.monotonic()
    time.sleep(1.5)
    shares = sup.cpu_shares()
    for proc in sup.procs.values():
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    # busy: ~0.9 idle, ~0.5 with 2 cores loaded
    assert shares["busy"] > 0.2 and shares["parent"] > 0.2 and shares["idle"] < 0.1, shares


SUPERVISED_SLEEPER = """
import os, sys, time
from pathlib import Path
from bringup.supervisor import NodeSpec, Supervisor

class Sleeper(NodeSpec):
    def command(self):
        return [sys.executable, "-c", "import time; time.sleep(60)"]

sup = Supervisor([Sleeper("sleeper", "", nice=3)], Path(sys.argv[1]), probe=None, env=dict(os.environ))
sup.start_all(timeout=10.0)
print("pid", sup.procs["sleeper"].pid, flush=True)
time.sleep(60)
"""


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) process."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_nodes_die_with_a_sigkilled_supervisor(tmp_path):
    """A SIGKILL of the bringup (a timeout's) leaves no node behind; the nodes keep their niceness."""
    parent = subprocess.Popen(
        [sys.executable, "-c", SUPERVISED_SLEEPER, str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    pid = int(next(line for line in parent.stdout if line.startswith("pid ")).split()[1])
    try:
        assert _running(pid) and os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0) + 3
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 2.0
        while _running(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(pid), "the node outlived its supervisor"
    finally:
        if _running(pid):
            os.kill(pid, signal.SIGKILL)
        parent.kill()
        parent.stdout.close()


def test_stop_all_can_keep_a_node_running_and_stops_it_later(tmp_path):
    """``keep`` leaves that node running (the fault benchmark watches the sim stop the robot while
    the rest of the graph is stopped); a later stop_all ends it."""

    class Sleeper(NodeSpec):
        def command(self):
            return [sys.executable, "-c", "import time; time.sleep(60)"]

    sup = Supervisor([Sleeper("sim", ""), Sleeper("control", "")], tmp_path, probe=None, env={})
    sup.start_all(timeout=10.0)
    pids = {name: proc.pid for name, proc in sup.procs.items()}
    try:
        codes = sup.stop_all(grace=2.0, keep=("sim",))
        assert set(codes) == {"control"} and codes["control"] is not None
        assert _running(pids["sim"]) and not _running(pids["control"])
        assert list(sup.procs) == ["sim"]
    finally:
        codes = sup.stop_all(grace=2.0)
    assert set(codes) == {"sim"} and not _running(pids["sim"])


def test_stop_all_signals_every_node_before_waiting_for_any(tmp_path):
    """A node slow to exit does not delay the others' SIGINT (the controller, stopping the robot,
    must not wait for the executive to exit)."""

    class Slow(NodeSpec):
        def command(self):  # on SIGINT: note the time, take 1 s to exit
            code = (
                "import signal, sys, time\n"
                f"def on_int(*_):\n open({str(tmp_path / self.name)!r}, 'w').write(repr(time.time()))\n"
                " time.sleep(1.0); sys.exit(0)\n"
                "signal.signal(signal.SIGINT, on_int)\n"
                "time.sleep(60)\n"
            )
            return [sys.executable, "-c", code]

    sup = Supervisor([Slow("control", ""), Slow("executive", "")], tmp_path, probe=None, env={})
    sup.start_all(timeout=10.0)
    time.sleep(0.5)  # both have their handler
    codes = sup.stop_all(grace=5.0)
    assert codes == {"executive": 0, "control": 0}
    heard = [float((tmp_path / n).read_text()) for n in ("control", "executive")]
    assert abs(heard[0] - heard[1]) < 0.5  # one after the other would be >= 1 s apart
