"""Cost of the /diagnostics bookkeeping (wipe_ros.health), and of the executive's /joint_states input.

1. In-process: one ``Health.heard`` (a message arrives), one ``Health.tick`` (a control tick), one
   ``Health.report`` of the controller's inputs (three 120 Hz streams over the 5 s window).
2. ``--executive``: the executive's CPU (% of one core, /proc) over ``--seconds`` with nothing
   arriving, then with /joint_states published at 120 Hz (the sim's state rate), wall time.

    python benchmarks/bench_health.py [--executive] [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from wipe_ros import rosenv
from wipe_ros.health import Health

STREAMS = ("/joint_states", "base pose (/odom)", "/wiper/wrench")


def bookkeeping(n: int = 100_000) -> None:
    health = Health()
    for stream in STREAMS:
        health.watch(stream, 0.2)
    t0 = time.perf_counter()
    for _ in range(n):
        health.heard(STREAMS[0])
    t1 = time.perf_counter()
    for _ in range(n):
        health.tick("control loop period")
    t2 = time.perf_counter()
    full = Health()
    for stream in STREAMS:
        full.watch(stream, 0.2)
        for _ in range(600):  # 120 Hz x 5 s
            full.heard(stream)
    for _ in range(200):
        full.tick("control loop period")
    t3 = time.perf_counter()
    for _ in range(1000):
        full.report()
    t4 = time.perf_counter()
    print(
        f"heard {1e6 * (t1 - t0) / n:.2f} us, tick {1e6 * (t2 - t1) / n:.2f} us, "
        f"report (3 streams at 120 Hz, 200 ticks) {(t4 - t3):.3f} ms"
    )


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def executive(seconds: float) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    rosenv.configure(rosenv.pick_domain_id())
    args = [sys.executable, "-m", "wipe_planner.executive", "--ros-args", "-p", "use_sim_time:=false"]
    proc = subprocess.Popen(args, env=rosenv.child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("bench_health_joint_states")
    pub = node.create_publisher(JointState, "/joint_states", 10)
    names = [f"joint_{i}" for i in range(10)]
    try:
        time.sleep(8.0)  # start-up and discovery
        for rate in (0.0, 120.0):
            c0, t0 = cpu_seconds(proc.pid), time.monotonic()
            due = t0
            while time.monotonic() - t0 < seconds:
                if rate:
                    msg = JointState(name=names, position=[0.0] * 10, velocity=[0.0] * 10, effort=[0.0] * 10)
                    msg.header.stamp = node.get_clock().now().to_msg()
                    pub.publish(msg)
                    due += 1.0 / rate
                else:
                    due += 0.1
                time.sleep(max(0.0, due - time.monotonic()))
            share = 100 * (cpu_seconds(proc.pid) - c0) / (time.monotonic() - t0)
            print(f"executive CPU with /joint_states at {rate:.0f} Hz: {share:.1f} % of a core over {seconds:.0f} s")
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        node.destroy_node()
        rclpy.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--executive", action="store_true", help="also the executive's CPU with and without /joint_states")
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    bookkeeping()
    if args.executive:
        executive(args.seconds)


if __name__ == "__main__":
    main()
