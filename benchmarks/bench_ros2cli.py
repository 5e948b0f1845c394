"""Start-up latency of ``ros2 topic echo --once`` on a running topic (goal: <= 1.5 s), Python
start-up, DDS discovery and the first message included, as a user at a shell sees it.

Starts a publisher of std_msgs/String at 10 Hz in its own process and ROS domain, then times
``--runs`` runs of the venv's ``ros2 topic echo --once /bench/chatter`` (the type from the graph)
and of the same with the type given, each a fresh process. Also times ``ros2 --help`` (the
interpreter and argparse alone) and ``ros2 topic list`` (a full listing, which listens for one
Fast DDS announcement period by design).

Twice: with Fast DDS's default participant announcements (every 3 s: a running publisher answers
a new participant only then, so discovery takes 0..3 s), and with every process loading
wipe_ros/fastdds_discovery.xml (every 0.5 s).

    python benchmarks/bench_ros2cli.py [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from wipe_ros import rosenv
from wipe_ros.rosenv import DISCOVERY_PROFILE

ROS2 = str(Path(sys.executable).with_name("ros2"))
PUBLISHER = """
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("bench_talker")
pub = node.create_publisher(String, "/bench/chatter", 10)
node.create_timer(0.1, lambda: pub.publish(String(data="wipe")))
print("READY", flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def time_command(args: list[str], env: dict, runs: int, expect: str) -> tuple[list[float], float]:
    """Wall times of ``runs`` runs, and their mean CPU time (user + sys), which a loaded machine
    does not inflate: on an idle one, wall is about CPU plus the discovery wait."""
    walls, cpu_before = [], _children_cpu()
    for _ in range(runs):
        start = time.perf_counter()
        result = subprocess.run([ROS2, *args], env=env, capture_output=True, text=True, timeout=60)
        walls.append(time.perf_counter() - start)
        if result.returncode != 0 or expect not in result.stdout:
            sys.exit(f"ros2 {' '.join(args)} failed: {result.stderr.strip()}")
    return walls, (_children_cpu() - cpu_before) / runs


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def report(label: str, timed: tuple[list[float], float]) -> list[float]:
    walls, cpu = sorted(timed[0]), timed[1]
    p90 = walls[min(len(walls) - 1, round(0.9 * (len(walls) - 1)))]
    print(
        f"{label:<58} wall median {statistics.median(walls):.3f} s  min {walls[0]:.3f}  p90 {p90:.3f}  "
        f"max {walls[-1]:.3f}  CPU {cpu:.3f} s  (n={len(walls)})"
    )
    return walls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="runs of each command")
    args = parser.parse_args()
    domain = rosenv.pick_domain_id()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    report("ros2 --help", time_command(["--help"], rosenv.child_env(domain), args.runs, "usage"))
    for title, extra in (
        ("Fast DDS defaults", {}),
        ("fastdds_discovery.xml", {"FASTRTPS_DEFAULT_PROFILES_FILE": str(DISCOVERY_PROFILE)}),
    ):
        print(f"-- {title}")
        env = rosenv.child_env(domain, **extra)
        talker = subprocess.Popen([sys.executable, "-c", PUBLISHER], env=env, stdout=subprocess.PIPE, text=True)
        try:
            assert talker.stdout.readline().strip() == "READY"
            echo = report(
                "ros2 topic echo --once /bench/chatter",
                time_command(["topic", "echo", "--once", "/bench/chatter"], env, args.runs, "data: wipe"),
            )
            report(
                "ros2 topic echo --once /bench/chatter std_msgs/msg/String",
                time_command(
                    ["topic", "echo", "--once", "/bench/chatter", "std_msgs/msg/String"], env, args.runs, "data: wipe"
                ),
            )
            report("ros2 topic list", time_command(["topic", "list"], env, max(1, args.runs // 3), "/bench/chatter"))
            print(f"echo --once within the 1.5 s goal: {sum(w <= 1.5 for w in echo)}/{len(echo)} runs")
        finally:
            talker.terminate()
            talker.wait(timeout=10)
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
