"""The whole demo graph (the processes of ``make demo``, ``bringup.demo.node_specs``) on several
scene seeds, one fresh graph per seed, scored from the simulator's ground truth.

    python benchmarks/bench_demo.py --task spills --seeds 3 [--first-seed 0] [--max-wipes 20]

Per seed: the executive's result; wipes executed (the controller finished them), stopped (the
controller's safety checks; with their reasons) and refused (a round whose wipes the optimizer
refused at every length, fallback included: an ``optimize`` feedback with no ``execute`` after it);
the /trajopt/plan requests planned of those made (shortened retries included);
spills: the true dirty cells of /sim/dirt_truth's mask before and after and the share removed, and
of those the pixels in and out of the pad's reach (true chairs and bin, :func:`true_reaches`);
crumbs: particles in the bin and on the table within 15 cm of its centre (paper §VI), and those that
start where no reachable push gets behind them (``bin_push.pushable``, true chairs and bin); wall time;
the largest pad normal force (PyBullet's contact forces, every physics step; on the table alone;
the physics steps above 25 N; beside it the controller's F/T reading from its feedback); contacts
of robot links other than the pad with the
table, a chair or the bin (``wipe_sim.world.TruthTally``, from /sim/truth_summary). Then one summary line.
Per seed, ``--out`` keeps the nodes' logs, ``metrics.json`` (the goal's history and executions) and
``truth.json`` (the truth summaries before and after).

A full run loads both cores of the demo machine for minutes per seed: keep other work off it.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from wipe_ros import rosenv  # noqa: E402

rosenv.configure(rosenv.pick_domain_id())

import rclpy  # noqa: E402
from action_msgs.msg import GoalStatus, GoalStatusArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_action_status_default  # noqa: E402

from bringup.demo import (  # noqa: E402
    GoalTimeout,
    Recorder,
    available,
    iou_stats,
    node_specs,
    parse_overrides,
    run_task,
    spin_until,
)
from bringup.supervisor import GraphProbe, Supervisor  # noqa: E402
from bringup.truth import Truth, contacts_text, dirt_text, force_text  # noqa: E402
from wipe_msgs.action import ExecuteTrajectory  # noqa: E402
from wipe_ros.convert import cloud_to_xyz  # noqa: E402

TERMINAL = {
    GoalStatus.STATUS_SUCCEEDED: "succeeded",
    GoalStatus.STATUS_ABORTED: "stopped",
    GoalStatus.STATUS_CANCELED: "cancelled",
}


class ControllerResults:
    """Every /control/execute goal's end, read like any action client reads it: the status topic
    names the goals that ended, ``get_result`` gives each one's result (success, message, max_force)."""

    def __init__(self, node):
        self.node = node
        self.results: dict[bytes, tuple[str, str]] = {}
        self._asked: set[bytes] = set()
        self._client = node.create_client(
            ExecuteTrajectory.Impl.GetResultService, "/control/execute/_action/get_result"
        )
        node.create_subscription(
            GoalStatusArray, "/control/execute/_action/status", self._on_status, qos_profile_action_status_default
        )

    def _on_status(self, msg: GoalStatusArray) -> None:
        for st in msg.status_list:
            key = bytes(st.goal_info.goal_id.uuid)
            if st.status in TERMINAL and key not in self._asked:
                self._asked.add(key)
                request = ExecuteTrajectory.Impl.GetResultService.Request(goal_id=st.goal_info.goal_id)
                future = self._client.call_async(request)
                future.add_done_callback(lambda f, k=key, s=TERMINAL[st.status]: self._store(k, s, f))

    def _store(self, key: bytes, status: str, future) -> None:
        self.results[key] = (status, future.result().result.message)

    def pending(self) -> bool:
        return len(self.results) < len(self._asked)

    def take(self) -> list[tuple[str, str]]:
        out = list(self.results.values())
        self.results.clear()
        self._asked.clear()
        return out


class ObstaclePoints:
    """The perception's remembered obstacle points (/perception/obstacle_points, world) at each
    observation of the goal, saved per seed as ``obstacle_points.npz`` (arrays ``observation_<i>``)."""

    def __init__(self, node):
        from sensor_msgs.msg import PointCloud2

        self.latest, self.taken = None, []
        node.create_subscription(PointCloud2, "/perception/obstacle_points", lambda m: setattr(self, "latest", m), 1)

    def __call__(self, fb) -> None:
        if fb.stage == "observe" and self.latest is not None:
            self.taken.append(cloud_to_xyz(self.latest).astype(np.float32))

    def save(self, path: Path) -> None:
        np.savez_compressed(path, **{f"observation_{i}": p for i, p in enumerate(self.taken)})
        self.taken, self.latest = [], None


class Rounds:
    """Refused rounds from the /wipe_table feedback: an ``optimize`` stage with no ``execute`` before
    the next ``observe`` (or the end)."""

    def __init__(self):
        self.refused, self._optimized, self._executed = 0, False, False

    def __call__(self, fb) -> None:
        if fb.stage == "observe":
            self.close()
        self._optimized |= fb.stage == "optimize"
        self._executed |= fb.stage == "execute"

    def close(self) -> None:
        self.refused += self._optimized and not self._executed
        self._optimized = self._executed = False


def reason_kind(message: str) -> str:
    """A stop reason with its numbers left out, so that stops group by kind."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", message)


def true_reaches(task: str, seed: int):
    """(table size, wipe -> whether a free base pose reaches it), given the world's true chairs and
    bin grown by the planner's ``obstacle_margin`` (the test of /planner/reach_mask)."""
    from benchmarks.bench_reach import scene_boxes
    from wipe_trajopt.planner import default_planner
    from wipe_trajopt.reference import reachable

    table_pose, table_size, boxes = scene_boxes(seed, task)
    geo = default_planner().geo
    return table_size, lambda wipe: reachable(wipe, table_pose, table_size, boxes, geo)


def true_reach(table_size, reaches) -> np.ndarray:
    """(64, 64) bool: the pixels the pad can wipe from a free base pose (:func:`true_reaches`)."""
    from wipe_planner.reach_map import reach_map

    return reach_map(reaches, table_size, 0.15)


def unpushable_crumbs(seed: int, table_size, reaches) -> int:
    """Crumbs that start where no reachable push gets behind them (``bin_push.pushable`` with
    :func:`true_reaches`): the bin's share can reach 1 - these/start at most."""
    from wipe_planner.bin_push import BinParams, cost_to_go, pushable
    from wipe_sim.world import Scene, World

    params = BinParams(lead=0.025)
    ok = pushable(cost_to_go(table_size, params, reaches), table_size, params, reaches)
    world = World(Scene(task="crumbs", seed=seed))
    xy = world.dirt_table_frame()[0][:, :2]
    world.close()
    rows, cols = ok.shape
    r = np.clip((xy[:, 1] / params.cell).astype(int), 0, rows - 1)
    c = np.clip((xy[:, 0] / params.cell).astype(int), 0, cols - 1)
    return int(np.count_nonzero(~ok[r, c]))


def in_reach(mask, reach: np.ndarray) -> tuple[int, int]:
    """(dirty pixels in reach, out of reach) of a true mask (None: (0, 0))."""
    if mask is None:
        return 0, 0
    dirty = np.squeeze(mask) > 0
    return int(np.count_nonzero(dirty & reach)), int(np.count_nonzero(dirty & ~reach))


def trajopt_tally(log: Path) -> tuple[int, int]:
    """(requests planned, requests) in a wipe_trajopt log (every /trajopt/plan call, retries included)."""
    if not log.exists():
        return 0, 0
    lines = [line for line in log.read_text().splitlines() if "request {" in line]
    return sum("planned in" in line for line in lines), len(lines)


def run_seed(node, executor, recorder, results, truth, points, args, seed: int, overrides) -> dict:
    table_size, reaches = true_reaches(args.task, seed)
    reach = true_reach(table_size, reaches)
    unpushable = unpushable_crumbs(seed, table_size, reaches) if args.task == "crumbs" else 0
    specs = node_specs(args.task, seed, args.rtf, False, overrides)
    missing = [s.name for s in specs if not available(s)]
    if missing:
        raise RuntimeError(f"not built: {', '.join(missing)}")
    supervisor = Supervisor(specs, args.out / f"{args.task}_{seed}", GraphProbe(node))
    truth.latest = None
    results.take()
    try:
        supervisor.start_all(timeout=120.0, spin=lambda t: executor.spin_once(timeout_sec=t))
        if not spin_until(executor, lambda: truth.latest is not None, 30.0):
            raise RuntimeError("no /sim/truth_summary from wipe_sim")
        spin_until(executor, lambda: recorder.image("/sim/dirt_truth") is not None, 10.0)
        before, wall0, reach0 = truth.latest, time.monotonic(), in_reach(recorder.image("/sim/dirt_truth"), reach)
        rounds = Rounds()

        def on_feedback(fb):
            rounds(fb)
            points(fb)

        try:
            metrics = run_task(
                node,
                executor,
                recorder,
                supervisor,
                args.task,
                args.max_wipes,
                args.out,
                args.timeout,
                on_feedback=on_feedback,
                write_report=False,
                truth=truth,
            )
        except GoalTimeout as err:  # the goal was cancelled: score what the robot did until then
            metrics = {
                "message": str(err),
                "success": False,
                "wall_time_s": args.timeout,
                "history": err.history,
                "executions": recorder.take_executions(),
            }
            metrics["wipes"] = [list(map(float, w)) for w in recorder.wipes]  # every wipe the planner proposed
            recorder.wipes.clear()
            recorder.take_plans()
        rounds.close()
        (args.out / f"{args.task}_{seed}" / "metrics.json").write_text(json.dumps(metrics))  # history, executions
        points.save(args.out / f"{args.task}_{seed}" / "obstacle_points.npz")
        t_end = truth.latest["t"]
        spin_until(executor, lambda: truth.latest["t"] > t_end + 0.5 and not results.pending(), 10.0)
        after, wall1, reach1 = truth.latest, time.monotonic(), in_reach(recorder.image("/sim/dirt_truth"), reach)
        (args.out / f"{args.task}_{seed}" / "truth.json").write_text(json.dumps({"before": before, "after": after}))
        cpu = supervisor.cpu_shares()
    finally:
        supervisor.stop_all()
    stops = results.take()
    ft_peak = max((max(run["force"]) for run in metrics["executions"] if run.get("force")), default=0.0)
    return {
        "seed": seed,
        "message": metrics["message"],
        "success": metrics["success"],
        "executed": sum(s == "succeeded" for s, _ in stops),
        "stopped": [m for s, m in stops if s == "stopped"],
        "refused": rounds.refused,
        "before": before,
        "after": after,
        "wall_s": metrics["wall_time_s"],
        "peak_force": after["peak_pad_force"],
        "ft_peak_force": ft_peak,
        "contacts": after["contacts"],
        "cpu_share": cpu,
        "rtf": (after["t"] - before["t"]) / (wall1 - wall0),
        "iou": iou_stats(metrics["history"]),
        "reach": {"before": reach0, "after": reach1, "out_of_reach_px": int(np.count_nonzero(~reach))},
        "trajopt": trajopt_tally(args.out / f"{args.task}_{seed}" / "wipe_trajopt.log"),
        "unpushable": unpushable,
    }


def reach_text(r: dict) -> str:
    """Spills: the true dirty pixels the pad can reach, before and after, and those it cannot."""
    (b, out_b), (a, out_a) = r["reach"]["before"], r["reach"]["after"]
    return (
        f"in reach {b} -> {a} true dirty px ({1 - a / b if b else float('nan'):.0%} removed), "
        f"out of reach {out_b} -> {out_a} ({r['reach']['out_of_reach_px']} px of the table)"
    )


def iou_text(iou) -> str:
    median, worst = iou
    return "n/a" if median is None else f"median {median:.2f}, worst {worst:.2f}"


def seed_line(task: str, r: dict) -> str:
    dirt, contacts = dirt_text(task, r["before"], r["after"]), contacts_text(r["after"])
    if task == "crumbs":
        dirt += f" ({r['unpushable']} started where no reachable push gets behind them)"
    stops = "; ".join(f"{n}x {k}" for k, n in Counter(map(reason_kind, r["stopped"])).items()) or "none"
    return (
        f"seed {r['seed']}: {r['message']}\n"
        f"  wipes executed {r['executed']}, refused {r['refused']}, stopped {len(r['stopped'])} "
        f"(trajopt planned {r['trajopt'][0]} of {r['trajopt'][1]} requests) | {dirt}"
        f"{'; ' + reach_text(r) if task == 'spills' else ''} | "
        f"{r['wall_s']:.0f} s (real-time factor {r['rtf']:.2f}) | {force_text(r['after'])}; F/T peak "
        f"{r['ft_peak_force']:.1f} N | "
        f"perceived-vs-true IoU {iou_text(r['iou'])}\n  other links touching the table, a chair or the "
        f"bin: {contacts}\n"
        f"  controller stops: {stops}\n  CPU share of one core since each node started: "
        + ", ".join(f"{name.removeprefix('wipe_')} {share:.0%}" for name, share in r["cpu_share"].items())
    )


def summary_line(task: str, rows: list[dict]) -> str:
    n = len(rows)
    text = (
        f"{task}, {n} seeds: {sum(r['success'] for r in rows)} succeeded; wipes executed "
        f"{sum(r['executed'] for r in rows)}, refused {sum(r['refused'] for r in rows)}, stopped "
        f"{sum(len(r['stopped']) for r in rows)} (trajopt planned {sum(r['trajopt'][0] for r in rows)} of "
        f"{sum(r['trajopt'][1] for r in rows)} requests)"
    )
    if task == "spills":
        before = sum(r["before"]["dirty_cells"] for r in rows)
        after = sum(r["after"]["dirty_cells"] for r in rows)
        text += f"; true dirty cells {before} -> {after} ({1 - after / max(before, 1):.0%} removed)"
        b, a = (sum(r["reach"][k][0] for r in rows) for k in ("before", "after"))
        clean = sum(r["reach"]["after"][0] <= 0.01 * max(r["reach"]["before"][0], 1) for r in rows)
        text += f", in reach {b} -> {a} ({1 - a / max(b, 1):.0%} removed; <= 1 % left in reach on {clean}/{n} seeds)"
    else:
        start = sum(r["after"]["dirt"]["start"] for r in rows)
        text += (
            f"; crumbs in the bin {sum(r['after']['dirt']['in_bin'] for r in rows)}/{start}, within 15 cm "
            f"{sum(r['after']['dirt']['near_centre'] for r in rows)}; {sum(r['unpushable'] for r in rows)} started "
            f"where no reachable push gets behind them"
        )
    ious = [r["iou"] for r in rows if r["iou"][0] is not None]
    if ious:
        text += (
            f"; perceived-vs-true IoU median {statistics.median(m for m, _ in ious):.2f} (of the seeds' "
            f"medians), worst {min(w for _, w in ious):.2f}"
        )
    contacts = sum(c["onsets"] for r in rows for c in r["contacts"].values())
    return (
        text + f"; wall median {statistics.median(r['wall_s'] for r in rows):.0f} s; {force_text(peak_of(rows))}; "
        f"other-link contacts {contacts} (in {sum(bool(r['contacts']) for r in rows)} seeds)"
    )


def peak_of(rows: list[dict]) -> dict:
    """The seeds' truth summaries merged for :func:`force_text`: the largest forces, the steps
    above the limit summed, the longest run."""
    afters = [r["after"] for r in rows]
    overs = [a.get("over_limit") or {} for a in afters]
    return {
        "peak_pad_force": max(a["peak_pad_force"] for a in afters),
        "peak_pad_table_force": max(a.get("peak_pad_table_force", a["peak_pad_force"]) for a in afters),
        "force_limit": afters[0].get("force_limit", 25.0),
        "over_limit": {
            k: f(o.get(k, 0) for o in overs) for k, f in (("steps", sum), ("onsets", sum), ("longest_s", max))
        },
        "over_limit_onsets": [o for a in afters for o in a.get("over_limit_onsets", [])],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=["crumbs", "spills"], required=True)
    ap.add_argument("--seeds", type=int, default=3, help="how many scene seeds")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--max-wipes", type=int, default=20, help="paper: N = 20")
    ap.add_argument("--rtf", type=float, default=1.0, help="simulation real-time factor")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall seconds per seed")
    ap.add_argument("--out", type=Path, default=None, help="node logs (default: a temporary folder)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    args = ap.parse_args()
    args.out = args.out or Path(tempfile.mkdtemp(prefix="bench_demo_"))
    print(f"[bench_demo] node logs under {args.out}", flush=True)
    overrides = parse_overrides(args.set)

    rclpy.init()
    node = rclpy.create_node("_bench_demo")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder, results, truth, points = Recorder(node), ControllerResults(node), Truth(node), ObstaclePoints(node)
    rows = []
    try:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            try:
                rows.append(run_seed(node, executor, recorder, results, truth, points, args, seed, overrides))
            except (RuntimeError, TimeoutError) as err:  # NodeDied is a RuntimeError
                print(f"seed {seed}: FAILED: {err}", flush=True)
                continue
            print(seed_line(args.task, rows[-1]), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if rows:
        print(summary_line(args.task, rows), flush=True)
    return 0 if len(rows) == args.seeds else 1


if __name__ == "__main__":
    sys.exit(main())
