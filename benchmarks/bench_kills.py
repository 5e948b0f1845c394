"""Kill each node mid-wipe (issue 18): the graph-level part of the fault benchmark.

    python benchmarks/bench_kills.py [--nodes wipe_control,wipe_executive] [--task spills] [--seed 79]

Per node: the demo's graph (``bringup.demo.node_specs``) on one scene, a /wipe_table goal, and
``--after`` s into the first /control/execute goal, with the robot moving, a SIGKILL of that node.
Then it does what ``bringup.demo`` does on a dead node (cancel the goal, stop the other nodes;
the sim, standing in for the robot and its drivers, stays to be watched) and prints how long the
robot took to stop (wall s from the kill until every joint velocity of /joint_states stays below
0.01 m/s or rad/s for 0.2 s), how the /wipe_table goal ended and the largest pad force after the
kill (the sim's truth). Target: stopped within 0.2 s of any node's death.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from wipe_ros import rosenv  # noqa: E402

rosenv.configure(rosenv.pick_domain_id())

import rclpy  # noqa: E402
from action_msgs.msg import GoalStatus, GoalStatusArray  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_action_status_default  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from bringup.demo import node_specs, spin_until  # noqa: E402
from bringup.supervisor import GraphProbe, Supervisor  # noqa: E402
from bringup.truth import Truth  # noqa: E402
from wipe_msgs.action import WipeTable  # noqa: E402

VICTIMS = ("wipe_control", "wipe_trajopt", "wipe_planner", "wipe_perception", "wipe_executive")
STILL = 0.01  # m/s or rad/s: every joint below this counts as stopped
HOLD = 0.2  # s the robot must stay still
TIMEOUT = 10.0  # s after the kill before "not stopped"


class Watch:
    """Wall receipt times and largest |velocity| of /joint_states; whether /control/execute has a goal executing."""

    def __init__(self, node):
        self.reset()
        node.create_subscription(JointState, "/joint_states", self._on_state, 50)
        node.create_subscription(
            GoalStatusArray, "/control/execute/_action/status", self._on_status, qos_profile_action_status_default
        )

    def reset(self) -> None:
        self.samples: list[tuple[float, float]] = []
        self.executing_since: float | None = None

    def _on_state(self, msg: JointState) -> None:
        v = np.abs(np.asarray(msg.velocity, float))
        self.samples.append((time.monotonic(), float(v.max()) if v.size else 0.0))

    def _on_status(self, msg: GoalStatusArray) -> None:
        running = any(s.status == GoalStatus.STATUS_EXECUTING for s in msg.status_list)
        if running and self.executing_since is None:
            self.executing_since = time.monotonic()

    def moving(self) -> bool:
        return bool(self.samples) and self.samples[-1][1] > 5 * STILL

    def stopped_at(self, t_kill: float) -> float | None:
        """Wall time from which every later sample (for at least HOLD s) is still, or None."""
        after = [(t, v) for t, v in self.samples if t >= t_kill]
        k = len(after)
        while k > 0 and after[k - 1][1] < STILL:  # the still run at the end
            k -= 1
        if k == len(after) or after[-1][0] - after[k][0] < HOLD:
            return None
        return after[k][0]


def trial(node, executor, watch: Watch, truth: Truth, args, victim: str, out: Path) -> dict:
    specs = node_specs(args.task, args.seed, 1.0, False, {})
    supervisor = Supervisor(specs, out / victim, GraphProbe(node))
    watch.reset()
    truth.latest = None
    client = ActionClient(node, WipeTable, "/wipe_table")
    row = {"node": victim}
    try:
        supervisor.start_all(timeout=120.0, spin=lambda t: executor.spin_once(timeout_sec=t))
        if not client.wait_for_server(timeout_sec=30.0):
            raise RuntimeError("no /wipe_table server")
        sent = client.send_goal_async(WipeTable.Goal(task=args.task, max_wipes=3))
        if not spin_until(executor, sent.done, 30.0) or not sent.result().accepted:
            raise RuntimeError("the executive did not accept the goal")
        handle = sent.result()
        result = handle.get_result_async()
        if not spin_until(executor, lambda: watch.executing_since is not None, 180.0):
            raise RuntimeError("no /control/execute goal within 180 s")
        spin_until(executor, lambda: time.monotonic() - watch.executing_since >= args.after and watch.moving(), 60.0)
        row["moving"] = watch.samples[-1][1] if watch.samples else 0.0
        peak0 = truth.latest["peak_pad_force"] if truth.latest else 0.0
        t_kill = time.monotonic()
        os.killpg(supervisor.procs[victim].pid, signal.SIGKILL)
        # what bringup.demo does on a dead node: cancel the goal, stop the graph (here the sim, the
        # robot's stand-in, is left running to be watched)
        spin_until(executor, lambda: supervisor.dead(victim), 5.0)
        row["noticed_s"] = time.monotonic() - t_kill
        handle.cancel_goal_async()
        stopper = threading.Thread(target=supervisor.stop_all, kwargs={"keep": ("wipe_sim",)})
        stopper.start()
        spin_until(executor, lambda: watch.stopped_at(t_kill) is not None, TIMEOUT)
        stopped = watch.stopped_at(t_kill)
        row["stop_s"] = None if stopped is None else stopped - t_kill
        spin_until(executor, lambda: result.done() and not stopper.is_alive(), 20.0)
        row["goal"] = f"status {result.result().status}" if result.done() else "no result (its server is gone)"
        peak = truth.latest["peak_pad_force"] if truth.latest else 0.0
        row["force_after_kill"] = peak if peak > peak0 else None
        stopper.join()
    finally:
        supervisor.stop_all()
        client.destroy()
    return row


def line(r: dict) -> str:
    stop = "not within %.0f s" % TIMEOUT if r.get("stop_s") is None else f"{r['stop_s']:.2f} s"
    force = "no new peak" if r.get("force_after_kill") is None else f"{r['force_after_kill']:.1f} N"
    return (
        f"{r['node']}: killed moving at {r.get('moving', 0.0):.2f} m/s or rad/s (fastest joint), its death "
        f"seen after {r.get('noticed_s', float('nan')):.2f} s, the robot stopped after {stop}; /wipe_table "
        f"{r.get('goal', '-')}; largest pad force after the kill: {force}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nodes", default=",".join(VICTIMS), help="comma-separated nodes to kill, one trial each")
    ap.add_argument("--task", choices=("crumbs", "spills"), default="spills")
    ap.add_argument("--seed", type=int, default=79)
    ap.add_argument("--after", type=float, default=3.0, help="s into the first /control/execute goal")
    ap.add_argument("--out", type=Path, default=None, help="node logs (default: a temporary folder)")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_kills_"))
    print(f"[bench_kills] node logs under {out}", flush=True)
    rclpy.init()
    node = rclpy.create_node("bench_kills")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    watch, truth = Watch(node), Truth(node)
    rows = []
    try:
        for victim in args.nodes.split(","):
            if victim not in VICTIMS:
                raise SystemExit(f"unknown node {victim!r}; one of {', '.join(VICTIMS)}")
            try:
                rows.append(trial(node, executor, watch, truth, args, victim, out))
            except RuntimeError as err:
                rows.append({"node": victim, "goal": f"trial failed: {err}"})
            print(line(rows[-1]), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    stops = [r["stop_s"] for r in rows if r.get("stop_s") is not None]
    late = [r["node"] for r in rows if r.get("stop_s") is None or r["stop_s"] > 0.2]
    print(
        f"{len(rows)} kills: robot stopped in {len(stops)} (slowest {max(stops, default=float('nan')):.2f} s); "
        f"later than 0.2 s or never: {', '.join(late) or 'none'}"
    )


if __name__ == "__main__":
    main()
