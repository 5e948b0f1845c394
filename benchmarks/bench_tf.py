"""/tf from the sim node: the rate at which ``world -> wiper`` resolves, and what publishing costs.

Two parts:

1. In this process, the cost of one /tf publish's steps (µs per call): the forward kinematics of the
   moving frames (``wipe_sim.frames``), packing them into a serialized TFMessage
   (``wipe_ros.convert.TFPacker``, what the node publishes) and, for comparison, building the same
   message from Python objects and serializing it (what ``publish(msg)`` would do).
2. The sim node in its own process and ROS domain (default parameters, headless): its CPU (user +
   sys, from /proc) per simulated second over windows with no /tf subscriber (the node skips /tf
   then) and windows with one, alternated; per simulated second (from /clock, subscribed in both)
   so that a loaded machine's lower real-time factor does not count as a saving. The subscriber
   (this process) composes ``world -> wiper`` from /tf_static and every /tf message, and counts
   the rates in sim time (the stamps) and wall time.

    python benchmarks/bench_tf.py [--seconds 10] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit

import numpy as np

from wipe_ros import rosenv


def per_call_us(fn, number: int = 2000, repeat: int = 5) -> float:
    """The best of ``repeat`` mean times of ``fn()`` (µs): the cost without the machine's other load."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def publish_steps() -> dict[str, float]:
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message

    from wipe_ros.convert import TFPacker, tf_message
    from wipe_sim.frames import FrameTree

    tree = FrameTree.from_file()
    packer = TFPacker(tree.moving_edges)
    q = np.random.default_rng(0).uniform(-1.0, 1.0, 10)
    stamp = Time(sec=12, nanosec=345)
    t, r = tree.moving_transforms(q)
    edges = [(p, c, t[i], r[i]) for i, (p, c) in enumerate(tree.moving_edges)]
    return {
        "forward kinematics (moving_transforms)": per_call_us(lambda: tree.moving_transforms(q)),
        "TFPacker.pack (published)": per_call_us(lambda: packer.pack(stamp, t, r)),
        "tf_message + serialize (not used)": per_call_us(lambda: serialize_message(tf_message(edges, stamp)), 500),
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def graph_measure(seconds: float, rounds: int) -> None:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosgraph_msgs.msg import Clock
    from tf2_msgs.msg import TFMessage

    from wipe_ros.convert import tf_edges
    from wipe_sim.frames import lookup

    env = rosenv.child_env(rosenv.pick_domain_id())
    rosenv.configure(int(env["ROS_DOMAIN_ID"]))
    log = tempfile.NamedTemporaryFile("w+", prefix="bench_tf_sim_", suffix=".log")
    sim = subprocess.Popen([sys.executable, "-m", "wipe_sim.node"], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "wipe_sim ready" not in open(log.name).read():
            if sim.poll() is not None or time.monotonic() > deadline:
                sys.exit(f"the sim node did not start:\n{open(log.name).read()}")
            time.sleep(0.2)
        rclpy.init()
        node = rclpy.create_node("bench_tf")
        static: dict = {}
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(
            TFMessage, "/tf_static", lambda m: static.update({c: (p, t, q) for p, c, t, q in tf_edges(m)}), latched
        )
        clock = [0.0]  # the latest /clock (s)

        def on_clock(msg) -> None:
            clock[0] = msg.clock.sec + 1e-9 * msg.clock.nanosec

        node.create_subscription(Clock, "/clock", on_clock, 10)
        deadline = time.monotonic() + 30
        while not static and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        if not static:
            sys.exit("no /tf_static within 30 s")
        time.sleep(2.0)  # start-up over
        idle, busy, sim_rates, wall_rates, resolved, total = [], [], [], [], 0, 0
        rtfs = []

        def window() -> float:
            """CPU seconds of the sim node per simulated second over ``seconds`` of wall time."""
            c0, s0, w0 = cpu_seconds(sim.pid), clock[0], time.monotonic()
            while time.monotonic() - w0 < seconds:
                rclpy.spin_once(node, timeout_sec=0.1)
            rtfs.append((clock[0] - s0) / (time.monotonic() - w0))
            return (cpu_seconds(sim.pid) - c0) / (clock[0] - s0)

        for _ in range(rounds):
            idle.append(window())
            stamps, arrivals = [], []

            def on_tf(msg):
                nonlocal resolved, total
                total += 1
                edges = {**static, **{c: (p, t, q) for p, c, t, q in tf_edges(msg)}}
                try:
                    lookup(edges, "world", "wiper")
                except LookupError:
                    return
                resolved += 1
                stamps.append(msg.transforms[0].header.stamp.sec + 1e-9 * msg.transforms[0].header.stamp.nanosec)
                arrivals.append(time.monotonic())

            sub = node.create_subscription(TFMessage, "/tf", on_tf, 100)
            while not arrivals:  # matched
                rclpy.spin_once(node, timeout_sec=0.1)
            busy.append(window())
            node.destroy_subscription(sub)
            sim_rates.append((len(stamps) - 1) / (stamps[-1] - stamps[0]))
            wall_rates.append((len(arrivals) - 1) / (arrivals[-1] - arrivals[0]))
        node.destroy_node()
        rclpy.shutdown()
    finally:
        sim.terminate()
        sim.wait(timeout=20)
    print(
        f"world -> wiper resolved from /tf + /tf_static: {resolved} of {total} /tf messages; "
        f"rate {np.median(sim_rates):.1f} Hz of sim time, {np.median(wall_rates):.1f} Hz of wall time "
        f"(median of {rounds} windows of {seconds:g} s)"
    )
    extra = np.array(busy) - np.array(idle)
    print(
        f"sim node CPU per simulated second (= share of a core at a real-time factor of 1): "
        f"{np.median(idle):.1%} without a /tf subscriber, {np.median(busy):.1%} with one: "
        f"{np.median(extra):+.1%} (pairs: {', '.join(f'{e:+.1%}' for e in extra)}; "
        f"real-time factor {min(rtfs):.2f}-{max(rtfs):.2f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each measuring window (wall s)")
    parser.add_argument("--rounds", type=int, default=3, help="windows without and with a /tf subscriber")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for step, us in publish_steps().items():
        print(f"{step:<42} {us:7.1f} µs per call")
    graph_measure(args.seconds, args.rounds)


if __name__ == "__main__":
    main()
