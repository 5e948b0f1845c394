"""The full simulated demo: start every node as its own process, ask the executive to wipe the
table, follow its progress, write a report (images, plots, metrics) under out/, stop everything.

    python -m bringup.demo --task spills --seed 3 --record --view (`make demo`: both tasks, both on)
    python -m bringup.demo --keep-running                  (leave the graph up for `ros2 ...`)

Every node reads bringup/params/<node>.yaml; `--set node.param=value` overrides one parameter.
With `--record` every topic goes to out/<task>/run.mcap (`python -m bringup.replay FILE` reads it);
with `--view` a Foxglove live view serves them on ws://localhost:8765 (bringup/view.py).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path

from bringup.supervisor import PARAMS_DIR, REPO, GraphProbe, NodeDied, NodeSpec, Supervisor
from bringup.truth import Truth, cleaned, verdict
from wipe_ros import rosenv

REACH_MASK = "/planner/reach_mask"  # latched: the pixels the pad can wipe, outlined in the report's masks


def node_specs(
    task: str,
    seed: int,
    rtf: float,
    gui: bool,
    overrides: dict[str, dict],
    record: Path | None = None,
    view_port: int = 0,
) -> list[NodeSpec]:
    """The graph of DESIGN.md, in start order, with what makes each node ready; with ``record`` or
    ``view_port``, the recorder (``bringup.record_node``) first, writing every topic to that MCAP
    file and serving the live view on that port. Perception, the
    two planners and the executive run at niceness 10: on 2 cores their bursts (a mask fusion, a
    trajectory solve) starved the control loop for up to 200 ms, and a controller that misses
    0.15 s of ticks while pressing lets the force run to 27-68 N (in-process, the commands held
    along their velocities meanwhile)."""
    sim_time = {"use_sim_time": True}
    specs = [
        NodeSpec(
            "wipe_sim",
            "wipe_sim.node",
            [("topic", "/clock"), ("topic", "/camera/color/image_raw")],
            overrides={"task": task, "seed": seed, "real_time_factor": rtf, "gui": gui},
        ),
        NodeSpec(
            "wipe_perception", "wipe_perception.node", [("topic", "/perception/dirt_mask")], overrides=sim_time, nice=10
        ),
        NodeSpec("wipe_planner", "wipe_planner.node", [("service", "/planner/plan_wipe")], overrides=sim_time, nice=10),
        NodeSpec("wipe_trajopt", "wipe_trajopt.node", [("service", "/trajopt/plan")], overrides=sim_time, nice=10),
        NodeSpec("wipe_control", "wipe_control.node", [("action", "/control/execute")], overrides=sim_time),
        NodeSpec("wipe_executive", "wipe_planner.executive", [("action", "/wipe_table")], overrides=sim_time, nice=10),
    ]
    if record is not None or view_port:
        # First: it is stopped last, after every node's final messages. Ready at once (it offers
        # nothing); it subscribes to each topic within a discovery period of its publisher.
        sinks = {"output": "" if record is None else str(record), "view_port": view_port}
        ready = [("port", str(view_port))] if view_port else []  # the view first: up within ~1 s of the start
        specs.insert(
            0, NodeSpec("wipe_record", "bringup.record_node", ready, overrides=sinks, nice=10, first=bool(view_port))
        )
    for spec in specs:
        spec.params_file = PARAMS_DIR / f"{spec.name}.yaml"
        spec.overrides = {**spec.overrides, **overrides.get(spec.name, {})}
    return specs


def available(spec: NodeSpec) -> bool:
    return importlib.util.find_spec(spec.module) is not None


class Recorder:
    """Subscribes to what the report shows: perceived and true masks, camera image, planned wipes,
    the optimizer's trajectories and the controller's feedback."""

    def __init__(self, node):
        from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
        from sensor_msgs.msg import Image
        from trajectory_msgs.msg import JointTrajectory

        from wipe_msgs.action import ExecuteTrajectory
        from wipe_msgs.msg import ObstacleArray, WipeAction

        self.lock = threading.Lock()
        self.latest: dict[str, object] = {}
        self.wipes: list[tuple[float, float, float, float]] = []
        for topic in ("/perception/dirt_mask", "/sim/dirt_truth", "/camera/color/image_raw"):
            # Best effort accepts both reliable and best-effort (sensor data) publishers.
            node.create_subscription(Image, topic, lambda m, t=topic: self._store(t, m), qos_profile_sensor_data)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Image, REACH_MASK, lambda m: self._store(REACH_MASK, m), latched)
        node.create_subscription(
            WipeAction, "/planner/wipe", lambda m: self.wipes.append((m.x, m.y, m.theta, m.length)), 10
        )
        self.plans: list[dict] = []  # every trajectory the optimizer published, for replay and plots
        node.create_subscription(JointTrajectory, "/trajopt/trajectory", self._on_plan, 10)
        node.create_subscription(ObstacleArray, "/perception/obstacles", lambda m: self._store("obstacles", m), 1)
        # The controller's action feedback (20 Hz): force, setpoint and tracking error of each execution.
        self.executions: dict[bytes, list[tuple[float, float, float, float, bool]]] = {}
        node.create_subscription(
            ExecuteTrajectory.Impl.FeedbackMessage, "/control/execute/_action/feedback", self._on_execution, 100
        )

    def _on_execution(self, msg) -> None:
        fb = msg.feedback
        with self.lock:
            self.executions.setdefault(bytes(msg.goal_id.uuid), []).append(
                (fb.time_from_start, fb.force, fb.force_setpoint, fb.tracking_error, bool(fb.in_contact_phase))
            )

    def _on_plan(self, msg) -> None:
        with self.lock:
            self.plans.append(
                {
                    "joint_names": list(msg.joint_names),
                    "t": [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points],
                    "positions": [list(p.positions) for p in msg.points],
                }
            )

    def boxes(self) -> list[list]:
        """The latest /perception/obstacles as [id, centre x, y, z, size x, y, z] (m), world frame."""
        with self.lock:
            msg = self.latest.get("obstacles")
        return (
            []
            if msg is None
            else [
                [
                    b.id,
                    *(
                        round(float(v), 3)
                        for v in (b.pose.position.x, b.pose.position.y, b.pose.position.z, b.size.x, b.size.y, b.size.z)
                    ),
                ]
                for b in msg.boxes
            ]
        )

    def take_plans(self) -> list[dict]:
        """Every trajectory published since the last call: joint names, times, positions."""
        with self.lock:
            plans, self.plans = self.plans, []
        return plans

    def take_executions(self) -> list[dict]:
        """Per executed trajectory, in order: arrays of t, force, setpoint, tracking error, contact flag."""
        with self.lock:
            runs, self.executions = list(self.executions.values()), {}
        cols = ("t", "force", "force_setpoint", "tracking_error", "in_contact")
        return [dict(zip(cols, map(list, zip(*rows)))) for rows in runs if rows]

    def _store(self, topic, msg) -> None:
        with self.lock:
            self.latest[topic] = msg

    def image(self, topic: str):
        import numpy as np

        with self.lock:
            msg = self.latest.get(topic)
        if msg is None:
            return None
        channels = 3 if msg.encoding in ("rgb8", "bgr8") else 1
        img = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, channels)
        return img[..., 0] if channels == 1 else img


class GoalTimeout(TimeoutError):
    """The goal was cancelled after the timeout; ``history`` holds its observations until then."""

    def __init__(self, message: str, history: list[dict]):
        super().__init__(message)
        self.history = history


def run_task(
    node,
    executor,
    recorder: Recorder,
    supervisor: Supervisor,
    task: str,
    max_wipes: int,
    out: Path,
    timeout: float,
    on_feedback=None,
    write_report: bool = True,
    truth=None,
) -> dict:
    """Send one /wipe_table goal, print its feedback, snapshot masks per wipe; return the metrics.
    ``on_feedback(feedback)`` also sees every feedback; ``write_report=False`` writes no files under
    ``out`` (benchmarks); with ``truth`` (:class:`bringup.truth.Truth`) each observation records the
    simulator's dirt counts (``World.dirt_summary``). Raises :class:`GoalTimeout` after ``timeout`` s."""
    import numpy as np
    from rclpy.action import ActionClient

    from wipe_msgs.action import WipeTable
    from wipe_perception.dirt_mask import iou

    client = ActionClient(node, WipeTable, "/wipe_table")
    if not client.wait_for_server(timeout_sec=10.0):
        raise RuntimeError("/wipe_table is not available")
    history: list[dict] = []
    snapshots: list[tuple[str, object, object]] = []
    executed: list[list[float]] = []  # [observation index before, x, y, theta, length] per wipe sent to execute
    t0 = time.monotonic()

    def feedback(fb_msg):
        fb = fb_msg.feedback
        if on_feedback is not None:
            on_feedback(fb)
        print(
            f"[demo] wipe {fb.wipe_index:2d} {fb.stage:8s} dirty px {fb.dirt_remaining:4d} "
            f"metric {fb.metric:.3f}  ({time.monotonic() - t0:5.1f} s)",
            flush=True,
        )
        if fb.stage == "observe":
            true_mask, perceived = recorder.image("/sim/dirt_truth"), recorder.image("/perception/dirt_mask")
            history.append(
                {
                    "wipe": int(fb.wipe_index),
                    "perceived_dirty_px": int(fb.dirt_remaining),
                    "metric": float(fb.metric),
                    "true_dirty_px": None if true_mask is None else int(np.count_nonzero(true_mask)),
                    "time_s": time.monotonic() - t0,
                    "iou": None if true_mask is None or perceived is None else iou(perceived, true_mask),
                    "obstacles": recorder.boxes(),
                    "truth_dirt": None if truth is None or truth.latest is None else truth.latest["dirt"],
                }
            )
            snapshots.append((f"after wipe {fb.wipe_index}", perceived, true_mask))
        elif fb.stage == "execute" and snapshots:  # the wipe as sent to the optimizer, after the last observation
            w = fb.last_wipe
            executed.append([len(snapshots) - 1, float(w.x), float(w.y), float(w.theta), float(w.length)])

    goal_future = client.send_goal_async(WipeTable.Goal(task=task, max_wipes=max_wipes), feedback_callback=feedback)
    while not goal_future.done():
        executor.spin_once(timeout_sec=0.05)
    handle = goal_future.result()
    if not handle.accepted:
        raise RuntimeError("executive rejected the goal")
    result_future = handle.get_result_async()
    while not result_future.done():
        executor.spin_once(timeout_sec=0.05)
        try:
            supervisor.check_alive()
        except NodeDied:
            handle.cancel_goal_async()  # the executive, if it lives, stops the controller and the robot
            raise
        if time.monotonic() - t0 > timeout:
            handle.cancel_goal_async()
            raise GoalTimeout(f"{task}: no result within {timeout:.0f} s", history)
    result = result_future.result().result
    executor.spin_once(timeout_sec=0.2)
    metrics = {
        "task": task,
        "success": bool(result.success),
        "message": result.message,
        "wipes_used": int(result.wipes_used),
        "final_metric": float(result.final_metric),
        "final_perceived_dirty_px": int(result.final_dirty_pixels),
        "wall_time_s": round(time.monotonic() - t0, 1),
        "history": history,
        "wipes": [list(map(float, w)) for w in recorder.wipes],
        "executed_wipes": executed,
        "executions": recorder.take_executions(),
    }
    true_mask = recorder.image("/sim/dirt_truth")
    if true_mask is not None:
        metrics["final_true_dirty_px"] = int(np.count_nonzero(true_mask))
    median, worst = iou_stats(history)
    if median is not None:  # perceived against true dirt at each observation
        metrics["iou_median"], metrics["iou_worst"] = median, worst
    if write_report:
        from bringup import report

        report.write_task(
            out / task, metrics, snapshots, recorder.image("/camera/color/image_raw"), reach=recorder.image(REACH_MASK)
        )
        (out / task / "plans.json").write_text(json.dumps(recorder.take_plans()))
    else:
        recorder.take_plans()
    recorder.wipes.clear()
    return metrics


def iou_stats(history: list[dict]) -> tuple[float | None, float | None]:
    """Median and worst perceived-vs-true IoU over a goal's observations ((None, None) without any)."""
    ious = [h["iou"] for h in history if h.get("iou") is not None]
    return (float(statistics.median(ious)), float(min(ious))) if ious else (None, None)


def parse_overrides(items: list[str]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for item in items:
        try:
            key, value = item.split("=", 1)
            node_name, param = key.split(".", 1)
        except ValueError:
            raise SystemExit(f"--set expects node.param=value, got {item!r}")
        out.setdefault(node_name, {})[param] = value
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=["crumbs", "spills", "both"], default="both")
    ap.add_argument("--seed", type=int, default=0, help="scene seed (chairs, dirt)")
    ap.add_argument("--max-wipes", type=int, default=20, help="paper: N = 20")
    ap.add_argument("--rtf", type=float, default=1.0, help="simulation real-time factor")
    ap.add_argument("--gui", action="store_true", help="PyBullet GUI (needs a display)")
    ap.add_argument("--out", type=Path, default=REPO / "out")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall seconds per task")
    ap.add_argument("--keep-running", action="store_true", help="leave the graph up after the demo (Ctrl-C stops)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="record every topic to <out>/<task>/run.mcap (`make demo` passes it; see bringup.replay)",
    )
    ap.add_argument(
        "--view",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="serve a Foxglove live view on ws://localhost:<view-port> (`make demo` passes it)",
    )
    ap.add_argument("--view-port", type=int, default=8765)
    args = ap.parse_args(argv)

    try:
        domain = domain_from_env()
    except ValueError as err:  # one line, no traceback
        print(f"[demo] {err}", file=sys.stderr, flush=True)
        return 2
    print(
        f"[demo] ROS_DOMAIN_ID={domain}, discovery {os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}; "
        f"report under {args.out}",
        flush=True,
    )

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    tasks = ["crumbs", "spills"] if args.task == "both" else [args.task]
    overrides = parse_overrides(args.set)
    rclpy.init()
    node = rclpy.create_node("_demo_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = Recorder(node)
    truth = Truth(node)
    summary: dict[str, dict] = {}
    code, stop = 0, False
    for task in tasks:
        record = args.out / task / "run.mcap" if args.record else None
        specs = node_specs(task, args.seed, args.rtf, args.gui, overrides, record, args.view_port if args.view else 0)
        missing = [s.name for s in specs if not available(s)]
        for name in missing:
            print(f"[demo] {name}: not built yet, skipped", flush=True)
        specs = [s for s in specs if s.name not in missing]
        supervisor = Supervisor(specs, args.out / "logs" / task, GraphProbe(node))
        try:
            supervisor.start_all(timeout=120.0, spin=lambda t: executor.spin_once(timeout_sec=t))
            if missing:
                print(f"[demo] the graph is incomplete ({', '.join(missing)} missing): no wipes run", flush=True)
                code = 1
            else:
                before = _fresh(executor, truth, None)
                summary[task] = run_task(
                    node, executor, recorder, supervisor, task, args.max_wipes, args.out, args.timeout, truth=truth
                )
                print(f"[demo] {task}: {summary[task]['message']}", flush=True)
                if record is not None:
                    summary[task]["recording"] = str(record)
                after = _fresh(executor, truth, before)
                if before is not None and after is not None:
                    summary[task]["truth"] = {
                        "cleaned": cleaned(task, before, after),
                        "verdict": verdict(task, before, after),
                        "before": before,
                        "after": after,
                    }
                    print(f"[demo] {task}: {summary[task]['truth']['verdict']}", flush=True)
                code |= 0 if summary[task]["success"] else 1
            if args.keep_running:
                print("[demo] graph is up; try `ros2 node list` in another shell. Ctrl-C stops.", flush=True)
                while True:
                    executor.spin_once(timeout_sec=0.5)
                    supervisor.check_alive()
        except KeyboardInterrupt:
            print("[demo] interrupted", flush=True)
            code = 130
        except NodeDied as err:  # a fault of the graph: no further task
            print(f"[demo] {task}: FAILED: {err}", file=sys.stderr, flush=True)
            code = 1
            stop = True
        except (TimeoutError, RuntimeError) as err:
            print(f"[demo] {task}: FAILED: {err}", file=sys.stderr, flush=True)
            code = 1
        finally:
            codes = supervisor.stop_all()
            print(f"[demo] stopped: {codes}", flush=True)
            if record is not None and record.exists():
                print(f"[demo] recording: {record} (python -m bringup.replay {record})", flush=True)
        if code == 130 or stop:
            break
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    if summary:
        from bringup import report

        report.write_index(args.out, summary)
        print(f"[demo] report: {args.out / 'report.md'}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return code


def domain_from_env() -> int:
    """ROS_DOMAIN_ID of the environment (unset or empty: 0), configured for this process and its
    children; ValueError unless an integer in 0..101 (ROS's advice: on Linux larger ids may clash
    with ephemeral ports)."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
    try:
        domain = int(text)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer in 0..101, got {text!r}") from None
    rosenv.configure(domain)
    return domain


def spin_until(executor, done, seconds: float) -> bool:
    """Spin ``executor`` until ``done()`` or ``seconds`` have passed; whether ``done()``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if done():
            return True
        executor.spin_once(timeout_sec=0.05)
    return done()


def _fresh(executor, truth: Truth, previous: dict | None, seconds: float = 10.0) -> dict | None:
    """A /sim/truth_summary newer than ``previous`` (any, where None), or None after ``seconds``."""

    def newer() -> bool:
        return truth.latest is not None and (previous is None or truth.latest["t"] > previous["t"])

    return truth.latest if spin_until(executor, newer, seconds) else None


if __name__ == "__main__":
    sys.exit(main())
