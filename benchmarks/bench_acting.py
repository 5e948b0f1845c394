"""The acting half in the ROS graph: wipe_sim (PyBullet), wipe_trajopt and wipe_control as their own
processes, and this script in the executive's place: for each scene (``/sim/reset`` with the next
seed) it asks /trajopt/plan for random wipes like the policies' (those of
``benchmarks/bench_trajopt.py``) from where the robot is, and executes every plan through the
/control/execute action, pressing at 10 N over its contact phase.

    python benchmarks/bench_acting.py [--scenes 4] [--wipes 4] [--seed 0]

Per executed wipe it prints the action's result (RMS normal-force error over the contact phase
once the setpoint has ramped up, and from the 20 Hz feedback after the landing, 0.5 s in; RMS and
largest tool tracking error; peak force) and whether the controller
finished it; then medians and maxima. Obstacles come from the sim's ground truth
(/sim/obstacles_truth) in the request, as perception would give them. Unlike
``python -m bringup.demo`` no perception, policy or executive share the 2 cores: this is the
controller and the simulator as a robot would run them, with DDS between them (the node figures
of issue 5); the demo's own figures include the load of the whole graph.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from wipe_ros import rosenv  # noqa: E402

rosenv.configure(rosenv.pick_domain_id())

import rclpy  # noqa: E402
from bench_trajopt import policy_like_wipe  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from bringup.demo import node_specs, parse_overrides  # noqa: E402
from bringup.supervisor import GraphProbe, Supervisor  # noqa: E402
from wipe_msgs.action import ExecuteTrajectory  # noqa: E402
from wipe_msgs.msg import ObstacleArray, WipeAction  # noqa: E402
from wipe_msgs.srv import PlanTrajectory  # noqa: E402


class Client(Node):
    """The executive's part: reset, plan, execute, collect the feedback."""

    def __init__(self) -> None:
        super().__init__("bench_acting")
        self.obstacles: ObstacleArray | None = None
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(
            ObstacleArray, "/sim/obstacles_truth", lambda m: setattr(self, "obstacles", m), latched
        )
        self.reset = self.create_client(Trigger, "/sim/reset")
        self.plan = self.create_client(PlanTrajectory, "/trajopt/plan")
        self.execute = ActionClient(self, ExecuteTrajectory, "/control/execute")
        self.params = AsyncParameterClient(self, "wipe_sim")


LANDING = 0.5
"""Seconds from the contact phase's start that the "after the landing" figure leaves out (the
setpoint's 0.3 s ramp and the pad settling on the table; tests/wipe_control/test_node.py's window)."""


def landed_rms(feedback, contact_start: float, contact_end: float) -> float:
    """RMS normal-force error (N) of the 20 Hz feedback from ``LANDING`` s into the contact phase to its end."""
    f = [
        fb.force - fb.force_setpoint for fb in feedback if contact_start + LANDING <= fb.time_from_start <= contact_end
    ]
    return float(np.sqrt(np.mean(np.square(f)))) if f else float("nan")


def wait(future, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > deadline:
            raise TimeoutError(f"no answer from {what} in {timeout:.0f} s")
        time.sleep(0.01)
    return future.result()


def run(args) -> list[dict]:
    rows: list[dict] = []
    rng = np.random.default_rng(args.seed)
    overrides = parse_overrides(args.set)
    if args.particles:
        overrides.setdefault("wipe_sim", {})["n_particles"] = args.particles
    acting = ("wipe_sim", "wipe_trajopt", "wipe_control")
    specs = [s for s in node_specs(args.task, args.seed, 1.0, False, overrides) if s.name in acting]
    rclpy.init()
    client = Client()
    executor = MultiThreadedExecutor()
    executor.add_node(client)
    threading.Thread(target=executor.spin, daemon=True).start()
    supervisor = Supervisor(specs, Path(tempfile.mkdtemp(prefix="bench_acting_")), GraphProbe(client))
    try:
        supervisor.start_all(timeout=120.0)
        for s in range(args.scenes):
            seed = args.seed + s
            wait(client.params.set_parameters([Parameter("seed", value=seed)]), 10.0, "wipe_sim parameters")
            client.obstacles = None
            reply = wait(client.reset.call_async(Trigger.Request()), 10.0, "/sim/reset")
            if not reply.success:
                raise RuntimeError(reply.message)
            deadline = time.monotonic() + 5.0
            while client.obstacles is None:  # the reset scene's boxes
                if time.monotonic() > deadline:
                    raise TimeoutError("no /sim/obstacles_truth after the reset")
                time.sleep(0.05)
            time.sleep(1.0)  # the controller hears the reset robot
            for w in range(args.wipes):
                x, y, theta, length = policy_like_wipe(rng)
                req = PlanTrajectory.Request(
                    wipe=WipeAction(x=x, y=y, theta=theta, length=length), obstacles=client.obstacles
                )
                plan = wait(client.plan.call_async(req), 120.0, "/trajopt/plan")
                row = {"scene": seed, "wipe": (x, y, theta, length), "planned": plan.success, "message": plan.message}
                if plan.success:
                    feedback = []
                    goal = ExecuteTrajectory.Goal(
                        trajectory=plan.trajectory,
                        force_setpoint=10.0,
                        contact_start=plan.contact_start,
                        contact_end=plan.contact_end,
                    )
                    handle = wait(
                        client.execute.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback)),
                        10.0,
                        "/control/execute",
                    )
                    if not handle.accepted:
                        raise RuntimeError("the controller rejected a plan of the optimizer")
                    result = wait(handle.get_result_async(), 300.0, "/control/execute result").result
                    row.update(
                        executed=result.success,
                        result=result.message,
                        rms_force=result.rms_force_error,
                        rms_tracking=result.rms_tracking_error,
                        max_force=result.max_force,
                        max_tracking=max((f.tracking_error for f in feedback), default=float("nan")),
                        contact=(plan.contact_start, plan.contact_end),
                        rms_force_landed=landed_rms(feedback, plan.contact_start, plan.contact_end),
                        feedback=[(f.time_from_start, f.force, f.force_setpoint, f.tracking_error) for f in feedback],
                    )
                    time.sleep(0.5)  # the arm settles before the next plan starts from it
                rows.append(row)
                status = (
                    f"executed {'to the end' if row['executed'] else 'STOPPED: ' + row['result']}; force RMS error "
                    f"{row['rms_force']:.2f} N ({row['rms_force_landed']:.2f} N after the landing), peak "
                    f"{row['max_force']:.1f} N; tool error RMS "
                    f"{100 * row['rms_tracking']:.2f} cm, max {100 * row['max_tracking']:.2f} cm"
                    if plan.success
                    else f"not planned: {plan.message[:100]}"
                )
                print(
                    f"scene {seed} wipe {w}: ({x:.2f}, {y:.2f}) theta {theta:.2f} length {length:.2f}: {status}",
                    flush=True,
                )
    finally:
        supervisor.stop_all()
        executor.shutdown(timeout_sec=2.0)
        client.destroy_node()
        rclpy.try_shutdown()
    return rows


def write_report(rows: list[dict], out: Path) -> None:
    """acting.json (every row, with the 20 Hz feedback) and acting.png (force and tool error per wipe)."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "acting.json").write_text(json.dumps(rows, indent=1) + "\n")
    runs = [r for r in rows if r.get("feedback")]
    if not runs:
        return
    fig, axes = plt.subplots(len(runs), 2, figsize=(10, 2.2 * len(runs)), squeeze=False)
    for (a, b), r in zip(axes, runs):
        t, f, f_ref, e = np.array(r["feedback"]).T
        a.axvspan(*r["contact"], color="tab:green", alpha=0.15)
        a.plot(t, f, lw=0.8, label="measured")
        a.plot(t, f_ref, "--", lw=0.8, label="setpoint")
        a.set_ylabel("normal force (N)")
        a.set_title(f"scene {r['scene']}: RMS error {r['rms_force']:.2f} N", fontsize=8)
        b.plot(t, 100 * e, color="tab:red", lw=0.8)
        b.set_ylabel("tool error (cm)")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("trajectory time (s)")
    fig.tight_layout()
    fig.savefig(out / "acting.png", dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--wipes", type=int, default=4, help="wipes per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--task", choices=("crumbs", "spills"), default="crumbs", help="the sim's dirt")
    ap.add_argument("--particles", type=int, default=0, help="dirt particles of the sim (0: the task's default)")
    ap.add_argument("--out", type=Path, help="write every wipe's feedback (JSON) and a plot of it (PNG) here")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a node parameter, as in python -m bringup.demo (e.g. wipe_control.hold_depth=false)",
    )
    args = ap.parse_args()
    rows = run(args)
    if args.out:
        write_report(rows, args.out)
    done = [r for r in rows if r["planned"]]
    print(f"planned {len(done)}/{len(rows)}; executed to the end {sum(r['executed'] for r in done)}/{len(done)}")
    if done:
        f = np.array([r["rms_force"] for r in done if r["executed"]])
        landed = np.array([r["rms_force_landed"] for r in done if r["executed"]])
        e = np.array([r["max_tracking"] for r in done])
        print(
            f"normal-force RMS error over the contact phase: median {np.median(f):.2f} N, max {f.max():.2f} N "
            f"(goal <= 1.5 N), within 1.5 N in {np.sum(f <= 1.5)}/{len(f)}; peak force max "
            f"{max(r['max_force'] for r in done):.1f} N"
        )
        print(
            f"  after the landing ({LANDING} s into the contact phase, 20 Hz feedback): median "
            f"{np.median(landed):.2f} N, "
            f"max {landed.max():.2f} N, within 1.5 N in {np.sum(landed <= 1.5)}/{len(landed)}"
        )
        print(
            f"largest tool tracking error: median {100 * np.median(e):.2f} cm, max {100 * e.max():.2f} "
            "cm (goal <= 2 cm)"
        )


if __name__ == "__main__":
    main()
