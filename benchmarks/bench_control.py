"""Control-loop rate and period jitter of ``python -m wipe_control.node`` (goal: >= 200 Hz, p99 period <= 8 ms).

Starts the node (wall clock: ``use_sim_time:=false``), publishes static /joint_states, /odom and
/wiper/wrench from this process, sends a goal that holds the robot still for ``--seconds`` and
records when each /arm/joint_commands message arrives here: the period a robot driver would see,
DDS delivery included. Before that, times one controller tick (:meth:`WipeController.step`).

With ``--wipe`` it also prints the wiping figures of the controller in-process against the
PyBullet world (the PyBullet tests' runs, tests/wipe_control/test_pybullet_wipe.py): normal-force
RMS error over the contact phase and end-effector tracking error, for the IK wipe and for a
wipe_trajopt plan, whole and its contact phase alone.

    python benchmarks/bench_control.py [--seconds 10] [--rate 250] [--wipe]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import WrenchStamped
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wipe_control.safety import STATE_JOINTS, validate_goal
from wipe_control.tracking import ControllerConfig, WholeBodyKinematics, WipeController
from wipe_msgs.action import ExecuteTrajectory
from wipe_ros import rosenv
from wipe_sim.robot import HOME_ARM_Q, urdf_path

X0 = np.r_[0.0, 0.0, 0.0, HOME_ARM_Q]


class Probe(Node):
    """Static sensors at 100 Hz; arrival times of the arm commands."""

    def __init__(self) -> None:
        super().__init__("bench_control_probe")
        self.arrivals: list[float] = []
        self.js = self.create_publisher(JointState, "/joint_states", 10)
        self.wrench = self.create_publisher(WrenchStamped, "/wiper/wrench", 10)
        self.create_subscription(
            JointState, "/arm/joint_commands", lambda _: self.arrivals.append(time.monotonic()), 50
        )
        self.create_timer(0.01, self.publish_sensors)

    def publish_sensors(self) -> None:
        self.js.publish(JointState(name=list(STATE_JOINTS), position=[float(v) for v in X0]))
        self.wrench.publish(WrenchStamped())


def hold_goal(seconds: float) -> ExecuteTrajectory.Goal:
    traj = JointTrajectory(joint_names=list(STATE_JOINTS))
    for t in (0.0, seconds):
        traj.points.append(JointTrajectoryPoint(positions=[float(v) for v in X0], time_from_start=Duration(sec=int(t))))
    return ExecuteTrajectory.Goal(trajectory=traj)


def node_loop(seconds: float, rate: float) -> np.ndarray:
    """Periods (s) between consecutive /arm/joint_commands during one goal."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wipe_control.node",
            "--ros-args",
            "-p",
            "use_sim_time:=false",
            "-p",
            f"control_rate:={rate}",
            # Only the loop is measured: a loaded machine may starve this probe's publishers for a while.
            "-p",
            "safety.watchdog_timeout:=1.0",
        ],
        env=rosenv.child_env(),
    )
    rclpy.init()
    probe = Probe()
    client = ActionClient(probe, ExecuteTrajectory, "/control/execute")
    executor = MultiThreadedExecutor()
    executor.add_node(probe)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        if not client.wait_for_server(timeout_sec=60.0):
            raise RuntimeError("wipe_control.node did not start")
        time.sleep(0.5)
        handle_future = client.send_goal_async(hold_goal(seconds))
        while not handle_future.done():
            time.sleep(0.01)
        result_future = handle_future.result().get_result_async()
        while not result_future.done():
            time.sleep(0.05)
        result = result_future.result().result
        if not result.success:
            raise RuntimeError(f"goal failed: {result.message}")
        print(f"node's own count: {result.message}")
        arrivals = np.array(probe.arrivals)
    finally:
        executor.shutdown(timeout_sec=2.0)
        probe.destroy_node()
        rclpy.shutdown()
        proc.terminate()
        proc.wait(timeout=10)
    return np.diff(arrivals[1:-1])  # the first and last commands bracket the goal, not the loop


def tick_cost(n: int = 2000) -> np.ndarray:
    """Wall time (s) of one WipeController.step, pure Python, no ROS."""
    kin = WholeBodyKinematics(urdf_path())
    goal = validate_goal(list(STATE_JOINTS), np.array([0.0, 10.0]), np.stack([X0, X0]), None, (2.0, 8.0), 10.0, 25.0)
    ctrl = WipeController(kin, goal, ControllerConfig(), ("s",))
    ctrl.safety.watchdog.feed("s", 0.0)
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        ctrl.step(2.0 + k * 0.004, 0.004, X0, 9.5, 0.0)
        times[k] = time.perf_counter() - t0
    return times


def wipe_figures() -> None:
    """Force and tracking figures of the PyBullet wipes (helpers shared with the tests)."""
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "wipe_control"))
    import test_pybullet_wipe as runs  # noqa: E402  (the tests' scenario code, not duplicated here)

    from wipe_sim.world import Scene

    kin = WholeBodyKinematics(urdf_path())

    def report(name, log, abort, window):
        t = log["t"]
        pressing = (t >= window[0] + 0.5) & (t <= window[1])
        rms = np.sqrt(np.mean((log["f_n"][pressing] - 10.0) ** 2)) if pressing.any() else float("nan")
        print(
            f"  {name}: {'aborted: ' + abort if abort else 'completed'}; force RMS error {rms:.2f} N "
            f"(goal <= 1.5) over {pressing.sum()} steps; peak contact force {log['f_true'].max():.1f} N; "
            f"max tracking error {log['tracking_error'].max() * 100:.2f} cm"
        )

    print("PyBullet wipes at 10 N (controller in-process, 240 Hz):")
    for lift in (0.0, -0.008, 0.008):
        log, _, abort, _ = runs.run_wipe(kin, lift)
        report(f"IK wipe, table {lift * 1000:+.0f} mm from plan", log, abort, runs.CONTACT)
    for delay in (0.05, 0.1):  # measurements late, as in a loaded graph
        log, _, abort, _ = runs.run_wipe(kin, delay=delay)
        report(f"IK wipe, joint states and wrench {delay * 1000:.0f} ms late", log, abort, runs.CONTACT)
    plan, failures = runs.first_trajopt_plan()
    if plan is None:
        print("  wipe_trajopt.plan_wipe solved none of the wipes: " + "; ".join(failures))
        return
    log, _, abort, _ = runs.run_plan(
        kin, plan.times, plan.states, None, plan.contact_window, Scene(particles=np.zeros((0, 2)), chairs=())
    )
    report(f"wipe_trajopt plan, whole ({plan.times[-1]:.1f} s)", log, abort, plan.contact_window)
    times, states, window, scene = runs.contact_slice(plan)
    log, _, abort, _ = runs.run_plan(kin, times, states, None, window, scene)
    report("wipe_trajopt plan, from 2.5 s before its contact phase to 2 s after", log, abort, window)
    log, _, abort, _ = runs.run_plan(kin, times, states, None, window, scene, delay=0.1)
    report(
        "wipe_trajopt plan, from 2.5 s before its contact phase to 2 s after, measurements 100 ms late",
        log,
        abort,
        window,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the measured goal (s)")
    ap.add_argument("--rate", type=float, default=250.0, help="control_rate parameter of the node (Hz)")
    ap.add_argument("--wipe", action="store_true", help="also print the PyBullet wiping figures")
    args = ap.parse_args()
    rosenv.configure(rosenv.pick_domain_id())
    cost = tick_cost()
    print(
        f"controller tick (WipeController.step): mean {cost.mean() * 1e6:.0f} us, p99 "
        f"{np.percentile(cost, 99) * 1e6:.0f} us"
    )
    periods = node_loop(args.seconds, args.rate)
    ms = periods * 1e3
    print(
        f"node loop at control_rate={args.rate:.0f} Hz over {args.seconds:.0f} s ({len(periods)} periods, "
        f"measured at a subscriber in another process):"
    )
    print(f"  rate {1.0 / periods.mean():.1f} Hz (goal >= 200)")
    print(
        f"  period mean {ms.mean():.2f} ms, p50 {np.percentile(ms, 50):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms "
        f"(goal <= 8), max {ms.max():.2f} ms, std {ms.std():.2f} ms"
    )
    if args.wipe:
        wipe_figures()


if __name__ == "__main__":
    main()
