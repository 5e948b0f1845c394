"""Idle CPU of each node under the sim's message load, the share of the 2 cores a node takes
while it waits (the demo's nodes wait most of the time).

One node at a time, alone, on sim time: this process publishes what the sim publishes at the
demo's rates (/clock, /joint_states and /wiper/wrench at 120 Hz, /odom at 30 Hz), and reads the node's CPU
from /proc over ``--seconds``.

    python benchmarks/bench_idle.py [--nodes wipe_planner.executive wipe_trajopt.node ...] [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from wipe_ros import rosenv

NODES = (
    "wipe_planner.executive",
    "wipe_trajopt.node",
    "wipe_planner.node",
    "wipe_perception.node",
    "wipe_control.node",
)
STREAMS = "/clock, /joint_states, /wiper/wrench 120 Hz, /odom 30 Hz"


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def idle_share(module: str, seconds: float, warmup: float) -> float:
    """% of one core that ``python -m module`` takes over ``seconds`` of the sim's streams."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from wipe_sim import robot

    args = [sys.executable, "-m", module, "--ros-args", "-p", "use_sim_time:=true"]
    proc = subprocess.Popen(args, env=rosenv.child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    node = rclpy.create_node("bench_idle_sim")
    clock_pub = node.create_publisher(Clock, "/clock", 10)
    joints_pub = node.create_publisher(JointState, "/joint_states", 10)
    odom_pub = node.create_publisher(Odometry, "/odom", 10)
    wrench_pub = node.create_publisher(WrenchStamped, "/wiper/wrench", 10)
    names = list(robot.JOINT_NAMES)
    start = time.monotonic()
    try:
        share, c0, t0 = None, None, None
        tick = 0
        while True:
            now = time.monotonic()
            if c0 is None and now - start >= warmup:  # start-up and discovery done
                c0, t0 = cpu_seconds(proc.pid), now
            if t0 is not None and now - t0 >= seconds:
                share = 100 * (cpu_seconds(proc.pid) - c0) / (now - t0)
                break
            stamp = Clock()
            stamp.clock.sec, stamp.clock.nanosec = divmod(tick * 1_000_000_000 // 120, 1_000_000_000)
            clock_pub.publish(stamp)
            msg = JointState(name=names, position=[0.0] * len(names), velocity=[0.0] * len(names))
            msg.header.stamp = stamp.clock
            joints_pub.publish(msg)
            wrench = WrenchStamped()
            wrench.header.stamp, wrench.header.frame_id = stamp.clock, "wiper_link"
            wrench_pub.publish(wrench)
            if tick % 4 == 0:
                odom = Odometry()
                odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp.clock, "odom", "base_link"
                odom.pose.pose.orientation.w = 1.0
                odom_pub.publish(odom)
            tick += 1
            time.sleep(max(0.0, start + tick / 120 - time.monotonic()))
        return share
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        node.destroy_node()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", nargs="+", default=list(NODES), help="node modules (python -m ...)")
    ap.add_argument("--seconds", type=float, default=20.0, help="measured window (s)")
    ap.add_argument("--warmup", type=float, default=8.0, help="start-up before the window (s)")
    args = ap.parse_args()
    import rclpy

    rosenv.configure(rosenv.pick_domain_id())
    rclpy.init()
    try:
        for module in args.nodes:
            share = idle_share(module, args.seconds, args.warmup)
            print(f"{module:26s} idle CPU {share:5.1f} % of a core ({STREAMS})")
    finally:
        rclpy.shutdown()


if __name__ == "__main__":
    main()
