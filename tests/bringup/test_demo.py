"""The demo: a bad ROS_DOMAIN_ID is one line on stderr and exit code 2; a node dying mid-goal is named
and the goal cancelled."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from bringup.supervisor import REPO


@pytest.mark.parametrize("domain", ["150", "abc", "-1"])
def test_a_bad_domain_id_is_one_line_and_exit_code_2(domain, tmp_path):
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    run = subprocess.run(
        [sys.executable, "-m", "bringup.demo", "--task", "crumbs", "--out", str(tmp_path)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert line.startswith("[demo] ROS_DOMAIN_ID must be") and "0..101" in line and domain in line


def test_a_node_dying_mid_goal_is_named_and_the_goal_cancelled(client_node, tmp_path):
    """run_task with a goal that never ends and a node process that exits: NodeDied names the node,
    and the goal is cancelled before the demo stops the graph."""
    from rclpy.action import ActionServer, CancelResponse

    from bringup.demo import Recorder, run_task
    from bringup.supervisor import NodeDied, Supervisor
    from wipe_msgs.action import WipeTable

    cancelled = []
    with client_node("_demo_test") as (node, executor):
        server = ActionServer(
            node,
            WipeTable,
            "/wipe_table",
            execute_callback=lambda handle: WipeTable.Result(),
            handle_accepted_callback=lambda handle: None,  # accepted, never executed: no result
            cancel_callback=lambda handle: cancelled.append(True) or CancelResponse.ACCEPT,
        )
        sup = Supervisor([], tmp_path, probe=None, env={})
        sup.procs["wipe_control"] = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(1.5)"])
        sup._logs["wipe_control"] = open(tmp_path / "wipe_control.log", "w")
        try:
            with pytest.raises(NodeDied, match="wipe_control exited with code 0"):
                run_task(node, executor, Recorder(node), sup, "crumbs", 3, tmp_path, 60.0, write_report=False)
            end = time.monotonic() + 5.0
            while not cancelled and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        finally:
            sup.stop_all()
            server.destroy()  # destroy_node leaves an action server in the graph: later tests would see it
    assert cancelled, "the goal was not cancelled"
