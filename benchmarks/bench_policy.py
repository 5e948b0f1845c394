"""The deployed planner's time per act() (network, shield and model-predictive selection with its
rollouts) and the /planner/plan_wipe round trip over ROS.

    python benchmarks/bench_policy.py [--calls 300] [--ros-calls 200] [--lookahead]

Target: act() <= 50 ms on one core, rollouts included (paper: 7 ms for the network alone). Masks
come from every scene family of wipe_sim.scenes (50-2000 particles). Prints the median and the
95th percentile per task, for the shipped policies.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import rclpy
import torch
from sensor_msgs.msg import Image

from wipe_msgs.srv import PlanWipe
from wipe_planner.policy import POLICY_DIR, TASKS, load_policy
from wipe_planner.selection import SelectionParams
from wipe_ros import rosenv
from wipe_sim.env import inflate, observe
from wipe_sim.scenes import sample_mix
from wipe_sim.sde import SDEParams


def masks(n: int, seed: int = 0) -> np.ndarray:
    """Masks of scenes of every family (the evidence; the node inflates them by 2 px for the network)."""
    positions = sample_mix("all", np.random.default_rng(seed), n)
    absent = np.isnan(positions).all(-1)
    return observe(np.nan_to_num(positions), absent, SDEParams())


def stats(seconds: list[float]) -> str:
    ms = 1e3 * np.asarray(seconds)
    return f"median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms"


def bench_act(calls: int, policy_dir: str, selection: SelectionParams) -> None:
    torch.set_num_threads(1)
    ms = masks(64)
    for task in TASKS:
        policy = load_policy(task, policy_dir, selection=selection)
        for m in ms[:10]:
            policy.act(inflate(m, 2), evidence=m)  # warm-up (numba compiles on the first call)
        times = []
        for i in range(calls):
            t = time.perf_counter()
            policy.act(inflate(ms[i % len(ms)], 2), evidence=ms[i % len(ms)])
            times.append(time.perf_counter() - t)
        print(
            f"act() {task:7s} one thread, K = {selection.samples}, M = {selection.rollouts}, "
            f"lookahead {selection.lookahead}: {stats(times)}"
        )


def bench_round_trip(calls: int, policy_dir: str) -> None:
    env = rosenv.child_env(rosenv.pick_domain_id())
    rosenv.configure(int(env["ROS_DOMAIN_ID"]))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wipe_planner.node",
            "--ros-args",
            "-p",
            "use_sim_time:=false",
            "-p",
            f"policy_dir:={policy_dir}",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rclpy.init()
    node = rclpy.create_node("bench_plan_wipe")
    client = node.create_client(PlanWipe, "/planner/plan_wipe")
    try:
        if not client.wait_for_service(timeout_sec=60.0):
            raise RuntimeError("/planner/plan_wipe did not come up within 60 s")
        requests = [
            PlanWipe.Request(
                mask=Image(height=64, width=64, encoding="mono8", step=64, data=m.tobytes()), task=TASKS[i % 2]
            )
            for i, m in enumerate(masks(64, seed=1))
        ]
        times = []
        for i in range(calls + 10):
            t = time.perf_counter()
            future = client.call_async(requests[i % len(requests)])
            rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
            if not (future.done() and future.result().success):
                raise RuntimeError(f"plan_wipe failed: {future.result()}")
            if i >= 10:  # the first calls set up the connection
                times.append(time.perf_counter() - t)
        print(f"/planner/plan_wipe round trip ({calls} calls, both tasks): {stats(times)}")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.terminate()
        proc.wait(timeout=20)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=300, help="act() calls per task")
    parser.add_argument("--samples", type=int, default=SelectionParams.samples, help="K of the selection")
    parser.add_argument("--rollouts", type=int, default=SelectionParams.rollouts, help="M of the selection")
    parser.add_argument(
        "--lookahead",
        type=int,
        choices=(0, 1),
        default=int(SelectionParams.lookahead),
        help="the selection looks two wipes ahead (1) or one (0)",
    )
    parser.add_argument("--ros-calls", type=int, default=200, help="service calls (0: skip the ROS benchmark)")
    parser.add_argument("--policy-dir", default=str(POLICY_DIR), help="policies to time (default: the shipped ones)")
    args = parser.parse_args()
    bench_act(
        args.calls,
        args.policy_dir,
        SelectionParams(samples=args.samples, rollouts=args.rollouts, lookahead=bool(args.lookahead)),
    )
    if args.ros_calls:
        bench_round_trip(args.ros_calls, args.policy_dir)


if __name__ == "__main__":
    main()
