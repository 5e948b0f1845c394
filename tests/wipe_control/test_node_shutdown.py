"""SIGTERM to `python -m wipe_control.node` while it executes a goal: the robot is stopped, the
goal ends, and the process exits (the goal waits on a worker thread, which would otherwise keep
the interpreter from exiting)."""

from __future__ import annotations

import subprocess
import time

from test_node import FakeRobot, execute_client, make_goal, send
from wipe_plans import ik_wipe_plan

from wipe_control.tracking import WholeBodyKinematics
from wipe_sim import robot


def test_sigterm_mid_goal_stops_the_robot_and_exits(start_node):
    times, states = ik_wipe_plan(WholeBodyKinematics(robot.urdf_path()))
    proc = start_node("wipe_control.node", merge_output=True, **{"safety.watchdog_timeout": 0.5})
    fake = FakeRobot(states[0])
    try:
        with execute_client("control_shutdown_test_client") as client:
            fake.reset(states[0])
            handle = send(client, make_goal(times, states))
            assert handle.accepted
            time.sleep(1.0)  # executing (the plan lasts several seconds)
            proc.terminate()
            start = time.monotonic()
            try:
                out, _ = proc.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
                raise AssertionError(f"wipe_control.node did not exit after SIGTERM mid-goal: {out[-2000:]}") from None
            assert time.monotonic() - start < 10.0
            assert proc.returncode == 0, out[-4000:]
            assert "shut down; robot stopped" in out, out[-4000:]
            assert "Traceback" not in out, out[-4000:]
    finally:
        fake.close()
