"""The recorder's coverage and cost: for each topic, the messages an independent subscriber in
this process counted and how many of them the MCAP file holds (target >= 99 %); the recorder's
own CPU (its log's last line); with ``--baseline`` the same run again without recording, for the
wall time and real-time factor that recording costs (target <= 10 % extra wall time).

    python benchmarks/bench_record.py --synthetic [--seconds 20]          publishers at the demo's rates
    python benchmarks/bench_record.py --task spills --max-wipes 2 [--baseline]    the demo graph

``--synthetic``: one process publishing the demo's stream (/clock, /joint_states, /odom and
/wiper/wrench at 120 Hz, commands at 100 Hz, camera images and a cloud at 5 Hz) and the recorder
alone. The demo: ``python -m bringup.demo --record`` as a subprocess, so the run is the real one.
A message counts as recorded when its bytes appear in the file. Per topic only the messages
while both were subscribed are judged: from a second after the later of the two first messages
to a second before the earlier of the two last ones (the recorder starts with the graph, after
this counter; its own startup parameter events precede its subscription). Topics with fewer
than 20 messages are shown but not judged.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from wipe_ros import rosenv  # noqa: E402

rosenv.configure(rosenv.pick_domain_id())

import rclpy  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from bringup.record import message_class  # noqa: E402
from bringup.replay import clock_seconds  # noqa: E402
from bringup.supervisor import REPO  # noqa: E402

EDGE_NS = 1_000_000_000
FEW = 20
"""Topics with fewer counted messages are shown, not judged: their messages are mostly a new
publisher's first, which any subscriber may miss while it is still matching (both are volatile)."""
CPU_LINE = re.compile(r"cpu ([\d.]+) s in ([\d.]+) s")


class TopicCounter:
    """Counts every message of every topic with a publisher: (receive time ns, hash of the bytes)."""

    def __init__(self, node):
        self.node = node
        self.seen: dict[str, list[tuple[int, int]]] = {}
        self.clock: list[tuple[int, float]] = []
        self._subs = {}
        node.create_timer(0.5, self.discover)

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._subs or any(p.startswith("_") for p in topic.split("/")):
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            qos = QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
            try:
                cls = message_class(types[0])
            except Exception as err:  # noqa: BLE001 - a type this process cannot load: not counted
                print(f"[bench] not counting {topic}: {err}", flush=True)
                self._subs[topic] = None
                continue
            rows = self.seen.setdefault(topic, [])

            def on_message(data, info, rows=rows, topic=topic):
                t = info["received_timestamp"] or time.time_ns()
                rows.append((t, hash(data)))
                if topic == "/clock":
                    self.clock.append((t, clock_seconds(data)))

            self._subs[topic] = self.node.create_subscription(cls, topic, on_message, qos, raw=True)

    def rtf(self) -> float | None:
        """Sim seconds per wall second over the /clock messages counted."""
        if len(self.clock) < 2:
            return None
        (w0, s0), (w1, s1) = self.clock[0], self.clock[-1]
        return (s1 - s0) / ((w1 - w0) * 1e-9)


def coverage(counted: dict[str, list[tuple[int, int]]], path: Path) -> list[tuple[str, int, int]]:
    """(topic, counted in the window, of those in the file) per topic the counter saw."""
    recorded: dict[str, Counter] = {}
    span: dict[str, tuple[int, int]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            recorded.setdefault(channel.topic, Counter())[hash(message.data)] += 1
            first, last = span.get(channel.topic, (message.log_time, message.log_time))
            span[channel.topic] = (min(first, message.log_time), max(last, message.log_time))
    rows = []
    for topic, seen in sorted(counted.items()):
        if not seen:
            rows.append((topic, 0, 0))
            continue
        # While both were subscribed: from the later first message to the earlier last one.
        rec_first, rec_last = span.get(topic, (seen[0][0], seen[-1][0]))
        first, last = max(seen[0][0], rec_first) + EDGE_NS, min(seen[-1][0], rec_last) - EDGE_NS
        window = Counter(h for t, h in seen if first <= t <= last) if len(seen) > 20 else Counter(h for _, h in seen)
        held = recorded.get(topic, Counter())
        rows.append((topic, sum(window.values()), sum(min(n, held[h]) for h, n in window.items())))
    return rows


def print_coverage(rows) -> bool:
    """The table; whether every topic of at least FEW messages has >= 99 % recorded."""
    print(f"{'topic':34s} {'counted':>8s} {'recorded':>9s} {'coverage':>9s}")
    ok = True
    for topic, n, caught in rows:
        share = caught / n if n else None
        ok &= n < FEW or share >= 0.99
        few = "  (few: not judged)" if n < FEW else ""
        print(f"{topic:34s} {n:8d} {caught:9d} {'-' if share is None else f'{100 * share:7.2f} %':>9s}{few}")
    total, caught = sum(r[1] for r in rows), sum(r[2] for r in rows)
    print(f"{'all':34s} {total:8d} {caught:9d} {100 * caught / max(total, 1):7.2f} %")
    print(f"every topic >= 99 %: {'yes' if ok else 'NO'}")
    return ok


def spin_while(executor, proc) -> None:
    while proc.poll() is None:
        executor.spin_once(timeout_sec=0.05)


SYNTHETIC = """
import sys, time, numpy as np, rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from rclpy.qos import qos_profile_sensor_data as sensor
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField
rclpy.init()
n = rclpy.create_node("_bench_record_publishers")
pubs = {t: n.create_publisher(c, t, q) for t, c, q in [
    ("/clock", Clock, 10), ("/joint_states", JointState, 10), ("/odom", Odometry, 10),
    ("/wiper/wrench", WrenchStamped, 10), ("/cmd_vel", Twist, 10), ("/arm/joint_commands", JointState, 10),
    ("/camera/color/image_raw", Image, sensor), ("/camera/depth/image_raw", Image, sensor),
    ("/lidar/points", PointCloud2, sensor)]}
rgb = Image(height=120, width=160, encoding="rgb8", step=480, data=np.random.bytes(57600))
depth = Image(height=120, width=160, encoding="32FC1", step=640, data=np.random.bytes(76800))
cloud = PointCloud2(height=1, width=2000, point_step=12, row_step=24000, is_dense=True, data=np.random.bytes(24000),
    fields=[PointField(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")])
joints = JointState(name=[f"j{i}" for i in range(10)], position=[0.1] * 10, velocity=[0.0] * 10)
t0, k = time.monotonic(), 0
end = t0 + float(sys.argv[1])
while time.monotonic() < end:
    now = k / 600.0  # a 600 Hz tick: 120 Hz state, 100 Hz commands, 5 Hz sensors
    stamp = Time(sec=int(now), nanosec=int(now % 1 * 1e9))
    if k % 5 == 0:
        pubs["/clock"].publish(Clock(clock=stamp))
        joints.header.stamp = stamp
        pubs["/joint_states"].publish(joints)
        pubs["/odom"].publish(Odometry())
        pubs["/wiper/wrench"].publish(WrenchStamped())
    if k % 6 == 0:
        pubs["/cmd_vel"].publish(Twist())
        pubs["/arm/joint_commands"].publish(joints)
    if k % 120 == 0:
        pubs["/camera/color/image_raw"].publish(rgb)
        pubs["/camera/depth/image_raw"].publish(depth)
        pubs["/lidar/points"].publish(cloud)
    k += 1
    time.sleep(max(0.0, t0 + k / 600.0 - time.monotonic()))
"""


def synthetic(seconds: float) -> int:
    out = Path(tempfile.mkdtemp(prefix="bench_record_"))
    env = rosenv.child_env()
    recorder = subprocess.Popen(
        [sys.executable, "-m", "bringup.record_node", "--ros-args", "-p", f"output:={out / 'run.mcap'}"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("_bench_record_counter")
    counter = TopicCounter(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    time.sleep(1.0)
    pubs = subprocess.Popen([sys.executable, "-c", SYNTHETIC, str(seconds)], env=env)
    spin_while(executor, pubs)
    recorder.send_signal(signal.SIGINT)
    log = recorder.communicate(timeout=30)[0]
    messages = sum(len(v) for v in counter.seen.values())
    print(f"synthetic stream: {messages} messages in {seconds:.0f} s ({messages / seconds:.0f} msg/s)")
    ok = print_coverage(coverage(counter.seen, out / "run.mcap"))
    cpu = CPU_LINE.search(log)
    if cpu:
        used, wall = map(float, cpu.groups())
        print(
            f"recorder cpu: {used:.2f} s in {wall:.1f} s = {100 * used / wall:.1f} % of a core "
            f"({1e6 * used / max(messages, 1):.0f} us per message); "
            f"file {(out / 'run.mcap').stat().st_size / 1e6:.1f} MB"
        )
    else:
        print(log)
    return 0 if ok else 1


def demo_run(args, record: bool) -> dict:
    """One ``bringup.demo`` run with the counter beside it: wall times, real-time factor, coverage."""
    out = Path(tempfile.mkdtemp(prefix="bench_record_demo_"))
    cmd = [sys.executable, "-m", "bringup.demo", "--task", args.task, "--seed", str(args.seed)]
    cmd += ["--max-wipes", str(args.max_wipes), "--timeout", str(args.timeout), "--out", str(out)]
    cmd.append("--record" if record else "--no-record")
    rclpy.init()
    node = rclpy.create_node("_bench_record_counter")
    counter = TopicCounter(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.monotonic()
    demo = subprocess.Popen(cmd, cwd=REPO, env=rosenv.child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(demo.stdout.read().decode(errors="replace").splitlines()))
    reader.start()
    spin_while(executor, demo)
    reader.join()
    wall = time.monotonic() - t0
    result = {"record": record, "exit": demo.returncode, "process_wall_s": round(wall, 1), "rtf": counter.rtf()}
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    task = summary.get(args.task, {})
    result.update(goal_wall_s=task.get("wall_time_s"), wipes=task.get("wipes_used"), message=task.get("message"))
    if record:
        log = (out / "logs" / args.task / "wipe_record.log").read_text()
        if cpu := CPU_LINE.search(log):
            result["recorder_cpu_s"], result["recorder_wall_s"] = map(float, cpu.groups())
        path = out / args.task / "run.mcap"
        result["file_mb"] = round(path.stat().st_size / 1e6, 1)
        result["coverage"] = coverage(counter.seen, path)
    node.destroy_node()
    rclpy.shutdown()
    if demo.returncode not in (0, 1):
        print("\n".join(lines[-30:]))
    print(f"[bench] out: {out}", flush=True)
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", action="store_true", help="the demo's message rates without the demo")
    ap.add_argument("--seconds", type=float, default=20.0, help="--synthetic: seconds of publishing")
    ap.add_argument("--task", choices=["crumbs", "spills"], default="spills")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-wipes", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300.0, help="wall seconds of the goal")
    ap.add_argument("--baseline", action="store_true", help="then the same run without recording")
    args = ap.parse_args()
    if args.synthetic:
        return synthetic(args.seconds)
    runs = [demo_run(args, record=True)] + ([demo_run(args, record=False)] if args.baseline else [])
    ok = print_coverage(runs[0].pop("coverage", []))
    for r in runs:
        print(json.dumps(r))
    rec = runs[0]
    if "recorder_cpu_s" in rec:
        cpu, wall = rec["recorder_cpu_s"], rec["recorder_wall_s"]
        print(f"recorder cpu: {cpu:.1f} s in {wall:.0f} s = {100 * cpu / wall:.1f} % of a core")
    if len(runs) == 2 and runs[1]["goal_wall_s"] and rec["goal_wall_s"]:
        extra = rec["goal_wall_s"] / runs[1]["goal_wall_s"] - 1
        print(f"goal wall time {rec['goal_wall_s']} s recorded vs {runs[1]['goal_wall_s']} s not: {100 * extra:+.1f} %")
        if rec["rtf"] and runs[1]["rtf"]:
            print(f"real-time factor {rec['rtf']:.3f} recorded vs {runs[1]['rtf']:.3f} not")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
