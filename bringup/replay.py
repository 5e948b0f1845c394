"""What a recorded run holds, and playing it back onto a graph.

    python -m bringup.replay out/spills/run.mcap                 topics, types, counts, rates, duration
    python -m bringup.replay out/spills/run.mcap --republish [--rate 2.0] [--topics /clock /odom]

``--republish`` publishes each message's recorded CDR bytes on its topic with its type, at the
recorded pace (log times, scaled by ``--rate``) and with the QoS its publishers offered. /clock
comes from the recording where it has one, else is made from the log times (``--clock-rate`` Hz).
Works on a file whose recorder was killed (no summary): it is then read from start to end.
"""

from __future__ import annotations

import argparse
import re
import struct
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from bringup.record import offers_from_yaml

CLOCK = "/clock"
NOT_REPUBLISHED = r"^/(rosout|parameter_events)$"
"""Logs and parameter changes of nodes that are not running: left out of a replay by default."""


@dataclass
class TopicStats:
    type: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    bytes: int = 0

    @property
    def rate_hz(self) -> float | None:
        """Mean rate between the first and the last message (None below two messages)."""
        if self.count < 2 or self.last_ns == self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class RunSummary:
    path: Path
    topics: dict[str, TopicStats] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    sim_start_s: float | None = None
    sim_end_s: float | None = None
    complete: bool = True
    """Whether the file has its summary (a recorder killed before closing it leaves none)."""

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


_TRUNCATED = (McapError, struct.error, ValueError, EOFError)


def _summary(f):
    """The file's summary section, or None where it has none (its recorder was killed)."""
    try:
        return make_reader(f).get_summary()
    except _TRUNCATED:
        return None
    finally:
        f.seek(0)


def iter_recorded(f, topics: list[str] | None = None):
    """(schema, channel, message) of each message: in log time order from a complete file; from
    one without a summary, in file order up to where it breaks off."""
    if _summary(f) is not None:
        yield from make_reader(f).iter_messages(topics=topics or None, log_time_order=True)
        return
    schemas, channels = {}, {}
    try:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None and (not topics or channel.topic in topics):
                    yield schemas.get(channel.schema_id), channel, record
    except _TRUNCATED:
        return


def clock_seconds(data: bytes) -> float:
    """The time of a CDR rosgraph_msgs/Clock (4-byte encapsulation header, int32 sec, uint32 nanosec)."""
    endian = "<" if data[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(endian + "iI", data, 4)
    return sec + 1e-9 * nanosec


def summarize(path: str | Path) -> RunSummary:
    """Per topic: type, message count, first and last log time, bytes; the sim time span of /clock."""
    out = RunSummary(Path(path))
    with open(path, "rb") as f:
        out.complete = _summary(f) is not None
        for topic, type_name, _ in _channels(f, None):  # topics without a message too
            out.topics[topic] = TopicStats(type_name)
        for schema, channel, message in iter_recorded(f):
            stats = out.topics.get(channel.topic)
            if stats is None:
                stats = out.topics[channel.topic] = TopicStats(schema.name if schema else "?")
            t = message.log_time
            stats.count += 1
            stats.bytes += len(message.data)
            stats.first_ns = t if stats.first_ns is None else min(stats.first_ns, t)
            stats.last_ns = t if stats.last_ns is None else max(stats.last_ns, t)
            if channel.topic == CLOCK:
                sim = clock_seconds(message.data)
                out.sim_start_s = sim if out.sim_start_s is None else min(out.sim_start_s, sim)
                out.sim_end_s = sim if out.sim_end_s is None else max(out.sim_end_s, sim)
    seen = [s for s in out.topics.values() if s.count]
    if seen:
        out.start_ns = min(s.first_ns for s in seen)
        out.end_ns = max(s.last_ns for s in seen)
    return out


def format_summary(s: RunSummary) -> str:
    def stamp(ns):
        return datetime.fromtimestamp(ns * 1e-9, timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"

    lines = [f"File:       {s.path} ({s.path.stat().st_size / 1e6:.1f} MB)"]
    if not s.complete:
        lines.append("            no summary (the recorder did not close it): read up to where it breaks off")
    if s.start_ns is None:
        return "\n".join(lines + ["Messages:   0"])
    lines += [
        f"Duration:   {s.duration_s:.1f} s (wall, receive times)",
        f"Start:      {stamp(s.start_ns)}",
        f"End:        {stamp(s.end_ns)}",
    ]
    if s.sim_start_s is not None:
        rtf = (s.sim_end_s - s.sim_start_s) / s.duration_s if s.duration_s > 0 else float("nan")
        lines.append(f"Sim time:   {s.sim_start_s:.2f} .. {s.sim_end_s:.2f} s (/clock; {rtf:.2f} sim s per wall s)")
    lines += [f"Messages:   {s.message_count}", f"Topics:     {len(s.topics)}", ""]
    width = max(len(t) for t in s.topics)
    type_width = max(len(t.type) for t in s.topics.values())
    lines.append(f"{'topic':{width}}  {'type':{type_width}}  {'count':>7}  {'rate':>9}  {'size':>9}")
    for topic in sorted(s.topics):
        t = s.topics[topic]
        rate = "-" if t.rate_hz is None else f"{t.rate_hz:.1f} Hz"
        lines.append(f"{topic:{width}}  {t.type:{type_width}}  {t.count:7d}  {rate:>9}  {t.bytes / 1e6:7.2f} MB")
    lines.append("(rates per wall second; size: the serialized messages, before the file's compression)")
    return "\n".join(lines)


def publisher_qos(offered_yaml: str, depth: int = 10):
    """The QoS to republish with: what the recorded publishers offered where they agreed on
    reliability and durability (rosbag2's rule), else reliable and volatile."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    offers = offers_from_yaml(offered_yaml) if offered_yaml else []
    same = offers and len({(o.reliability, o.durability) for o in offers}) == 1
    reliability, durability = (offers[0].reliability, offers[0].durability) if same else ("reliable", "volatile")
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort" else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


def republish(
    path: Path, rate: float, topics: list[str] | None, exclude: str, clock_rate: float, delay: float
) -> dict[str, int]:
    """Play the run back onto the graph; returns the messages published per topic."""
    import rclpy
    from rosgraph_msgs.msg import Clock

    from bringup.record import DefinitionNotFound, message_class

    rclpy.init()
    node = rclpy.create_node("wipe_replay")
    published: dict[str, int] = {}
    try:
        with open(path, "rb") as f:
            pubs = {}
            skip = re.compile(exclude) if exclude else None
            for topic, type_name, metadata in _channels(f, topics):
                pubs[topic] = None
                if skip is not None and skip.search(topic):
                    continue
                try:
                    cls = message_class(type_name)
                except (DefinitionNotFound, ValueError) as err:
                    print(f"[replay] {topic}: not republished ({err})", file=sys.stderr, flush=True)
                    continue
                pubs[topic] = node.create_publisher(cls, topic, publisher_qos(metadata.get("offered_qos_profiles", "")))
            recorded_clock = pubs.get(CLOCK) is not None
            print(f"[replay] {sum(p is not None for p in pubs.values())} topics; starting in {delay:.1f} s", flush=True)
            time.sleep(delay)  # discovery: let subscribers match the new publishers
            clock_pub = None if recorded_clock or clock_rate <= 0 else node.create_publisher(Clock, CLOCK, 10)
            wall0 = bag0 = next_clock = None
            for _, channel, message in iter_recorded(f, topics):
                pub = pubs.get(channel.topic)
                if pub is None:
                    continue
                if wall0 is None:
                    wall0, bag0 = time.monotonic(), message.log_time
                    next_clock = bag0
                due = wall0 + (message.log_time - bag0) * 1e-9 / rate
                while clock_pub is not None and next_clock <= message.log_time:
                    _sleep_until(wall0 + (next_clock - bag0) * 1e-9 / rate)
                    sec, nsec = divmod(next_clock, 1_000_000_000)
                    clock_pub.publish(Clock(clock=_time(sec, nsec)))
                    next_clock += int(1e9 / clock_rate)
                _sleep_until(due)
                pub.publish(message.data)
                published[channel.topic] = published.get(channel.topic, 0) + 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return published


def _time(sec: int, nsec: int):
    from builtin_interfaces.msg import Time

    return Time(sec=int(sec), nanosec=int(nsec))


def _channels(f, topics) -> list[tuple[str, str, dict]]:
    """(topic, type, metadata) of each recorded channel: from the summary, or a pass over a file
    without one."""
    summary = _summary(f)
    found = {}
    if summary is not None:
        for c in summary.channels.values():
            schema = summary.schemas.get(c.schema_id)
            found[c.topic] = (c.topic, schema.name if schema else "?", c.metadata)
    else:
        for schema, c, _ in iter_recorded(f):
            found.setdefault(c.topic, (c.topic, schema.name if schema else "?", c.metadata))
        f.seek(0)
    return [c for c in found.values() if not topics or c[0] in topics]


def _sleep_until(t: float) -> None:
    delay = t - time.monotonic()
    if delay > 0:
        time.sleep(delay)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", type=Path, help="an MCAP file written by the recorder (out/<task>/run.mcap)")
    ap.add_argument("--republish", action="store_true", help="play the run back onto the ROS graph")
    ap.add_argument("--rate", type=float, default=1.0, help="playback speed (2.0: twice as fast)")
    ap.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")
    ap.add_argument(
        "--exclude", default=NOT_REPUBLISHED, help=f"regex of topics not republished (default {NOT_REPUBLISHED!r})"
    )
    ap.add_argument("--clock-rate", type=float, default=100.0, help="Hz of /clock made when the run has none")
    ap.add_argument("--delay", type=float, default=1.0, help="seconds between advertising and playing")
    args = ap.parse_args(argv)
    if not args.file.is_file():
        print(f"[replay] no such file: {args.file}", file=sys.stderr)
        return 2
    if args.rate <= 0:
        print(f"[replay] --rate must be > 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        summary = summarize(args.file)
    except Exception as err:  # a truncated or foreign file: one line, no traceback
        print(f"[replay] cannot read {args.file}: {err}", file=sys.stderr)
        return 2
    print(format_summary(summary), flush=True)
    if args.republish:
        from wipe_ros import rosenv

        rosenv.configure()
        try:
            t0 = time.monotonic()
            counts = republish(args.file, args.rate, args.topics, args.exclude, args.clock_rate, args.delay)
        except KeyboardInterrupt:
            print("[replay] interrupted", flush=True)
            return 130
        n, seconds = sum(counts.values()), time.monotonic() - t0
        print(f"[replay] published {n} messages on {len(counts)} topics in {seconds:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
