"""The live view from a client's side: start the demo with --view, connect as Foxglove would,
and print how soon the server's info and channel list arrive (from the demo's start), then
subscribe to every channel for a while and print each topic's message rate and bytes.

    python benchmarks/bench_view.py --task spills --seconds 60
"""

from __future__ import annotations

import argparse
import json
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bringup.view import MESSAGE_DATA, Client  # noqa: E402
from wipe_ros import rosenv  # noqa: E402

#: Topics a viewer needs to see the run: the robot, the world, the dirt, the plans, the force.
WANTED = {
    "/robot_description",
    "/tf",
    "/tf_static",
    "/clock",
    "/camera/color/image_raw",
    "/sim/markers",
    "/perception/dirt_mask",
    "/perception/dirt_grid",
    "/perception/markers",
    "/wiper/wrench",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="spills", choices=["crumbs", "spills"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to watch every channel")
    ap.add_argument("--port", type=int, default=8765)
    args = ap.parse_args()

    env = rosenv.child_env(rosenv.pick_domain_id())
    out = Path(tempfile.mkdtemp(prefix="bench_view_"))
    cmd = [sys.executable, "-m", "bringup.demo", "--task", args.task, "--seed", str(args.seed), "--max-wipes", "2"]
    cmd += ["--view", "--view-port", str(args.port), "--out", str(out)]
    t0 = time.monotonic()
    demo = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        client = Client(args.port, timeout=60.0)
        t_connect = time.monotonic() - t0
        client.op("serverInfo")
        t_info = time.monotonic() - t0
        first = client.op("advertise")
        t_channels = time.monotonic() - t0
        print(f"[view] connected {t_connect:.2f} s, server info {t_info:.2f} s, first channel list {t_channels:.2f} s")
        print(f"[view]   first list: {len(first['channels'])} channels")
        channels = {c["topic"]: c for c in first["channels"]}
        end = time.monotonic() + 120.0
        while not WANTED <= set(channels) and time.monotonic() < end:
            try:
                for c in client.op("advertise", timeout=1.0)["channels"]:
                    channels[c["topic"]] = c
            except TimeoutError:
                pass
        missing = sorted(WANTED - set(channels))
        print(
            f"[view] the viewer's {len(WANTED)} topics advertised {time.monotonic() - t0:.1f} s after the start"
            + (f"; missing {missing}" if missing else "")
        )
        by_sub = {i: c["topic"] for i, c in enumerate(channels.values())}
        client.ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in by_sub.items()],
                }
            )
        )
        counts: dict[str, list[int]] = {t: [0, 0] for t in by_sub.values()}
        watch_end = time.monotonic() + args.seconds
        while time.monotonic() < watch_end:
            try:
                msg = client.ws.recv(timeout=max(watch_end - time.monotonic(), 0.01))
            except TimeoutError:
                break
            if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
                (sub,) = struct.unpack_from("<I", msg, 1)
                if sub in by_sub:
                    counts[by_sub[sub]][0] += 1
                    counts[by_sub[sub]][1] += len(msg) - 13
        print(f"[view] {args.seconds:.0f} s subscribed to all {len(by_sub)} channels:")
        for topic, (n, size) in sorted(counts.items()):
            rate, kb = n / args.seconds, size / args.seconds / 1e3
            print(f"[view]   {topic:32s} {n:6d} messages {rate:7.1f} msg/s {kb:8.1f} kB/s")
        client.close()
    finally:
        demo.send_signal(signal.SIGINT)
        try:
            log = demo.communicate(timeout=60)[0]
        except subprocess.TimeoutExpired:
            demo.kill()
            log = demo.communicate()[0]
    cpu = (
        [line for line in (out / "logs" / args.task / "wipe_record.log").read_text().splitlines() if "cpu" in line]
        if (out / "logs" / args.task / "wipe_record.log").exists()
        else []
    )
    print(f"[view] the view process: {cpu[-1].split('] ')[-1] if cpu else 'no log line'}")
    print("\n".join(log.splitlines()[-3:]))


if __name__ == "__main__":
    main()
