"""The recorder node: every topic of the graph into one MCAP file (``bringup.record.BagWriter``)
and, with ``view_port``, onto the Foxglove live view (``bringup.view.LiveView``).

    python -m bringup.record_node --ros-args -p output:=out/run.mcap
    python -m bringup.record_node --ros-args -p output:="" -p view_port:=8765   # the live view alone

Subscribes raw (the CDR bytes, never deserialized) to each topic that has a publisher, looking for
new topics every ``discovery_period`` s; each subscription asks for what its publishers offer
(transient local where all are latched, such as /tf_static, best effort where any is) and is
made again when the publishers change so that it still matches them all. A message's log time is
its receive time (wall clock, ns), its publish time the publisher's source timestamp. Runs on wall
time: the node must record before and without /clock.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from rclpy.node import Node

from bringup.record import BagWriter, DefinitionNotFound, Offer, message_class, request_for
from wipe_ros import params, shutdown


@dataclass(frozen=True)
class RecordSettings:
    output: str = "run.mcap"
    """Path of the MCAP file written (its folder is created; an existing file is replaced; empty: none)."""
    view_port: int = 0
    """Port of the Foxglove live view on localhost (0: no view)."""
    discovery_period: float = 1.0
    """Seconds between two looks at the graph for new topics and changed publishers."""
    include_hidden: bool = False
    """Also record hidden topics, an action's feedback and status (/x/_action/...), as `ros2 bag
    record --include-hidden-topics` does."""
    exclude: str = ""
    """Regular expression; topics whose full name matches it are not recorded (empty: none)."""
    queue_depth: int = 1000
    """History depth of each subscription: messages DDS keeps while the recorder is behind."""
    compression: str = "zstd"
    """Compression of the file's chunks: zstd, lz4 or none."""
    batch_period: float = 0.05
    """Shortest time between two takes of the waiting messages (s): fewer wake-ups, less CPU."""

    def __post_init__(self):
        if self.discovery_period <= 0:
            raise ValueError(f"discovery_period must be > 0 s, got {self.discovery_period}")
        if not 0 <= self.batch_period <= 1:
            raise ValueError(f"batch_period must be in [0, 1] s, got {self.batch_period}")
        if not 0 <= self.view_port <= 65535:
            raise ValueError(f"view_port must be in [0, 65535], got {self.view_port}")
        if not self.output and not self.view_port:
            raise ValueError("nothing to do: output is empty and view_port is 0")
        if self.queue_depth < 1:
            raise ValueError(f"queue_depth must be >= 1, got {self.queue_depth}")
        try:
            re.compile(self.exclude)
        except re.error as err:
            raise ValueError(f"exclude is not a regular expression: {err}") from None


CONFIGS = (RecordSettings(),)
STATIC = tuple(s.name for s in params.specs(RecordSettings()))


def offer_of(qos) -> Offer:
    """An rclpy QoSProfile (as get_publishers_info_by_topic reports it) as a plain Offer."""

    def ns(duration) -> int | None:
        value = duration.nanoseconds
        return None if value >= (1 << 63) - 1 or value == 0x7FFFFFFF * 10**9 + 0xFFFFFFFF else value

    return Offer(
        reliability=qos.reliability.name.lower(),
        durability=qos.durability.name.lower(),
        history=qos.history.name.lower(),
        depth=int(qos.depth),
        deadline_ns=ns(qos.deadline),
        lifespan_ns=ns(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration_ns=ns(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )


@dataclass
class _Recorded:
    subscription: object
    channels: list  # (sink, its channel id) for each sink
    request: tuple[str, str]
    publishers: int


class RecordNode(Node):
    """Records from its own loop (:meth:`run`), not from an executor: one wait on every
    subscription, then each ready one drained, at most every ``batch_period`` s. No parameter
    services: the parameters are read once at start."""

    def __init__(self):
        super().__init__("wipe_record", start_parameter_services=False)
        params.declare(self, *CONFIGS)
        self.settings = params.read(self, RecordSettings())
        self.writer = (
            BagWriter(self.settings.output, compression=self.settings.compression) if self.settings.output else None
        )
        self.view = None
        if self.settings.view_port:
            from bringup.view import LiveView

            self.view = LiveView(self.settings.view_port)
        self.sinks = [s for s in (self.writer, self.view) if s is not None]
        self._exclude = re.compile(self.settings.exclude) if self.settings.exclude else None
        self._recorded: dict[str, _Recorded] = {}
        self._skipped: set[str] = set()
        self._t0, self._cpu0 = time.monotonic(), time.process_time()
        if self.writer is not None:
            self.get_logger().info(f"recording every topic to {self.writer.path}")
        if self.view is not None:
            self.get_logger().info(f"live view on ws://localhost:{self.view.port} (Foxglove)")

    def discover(self) -> bool:
        """Subscribe to each new topic with a publisher; remake a subscription whose publishers
        changed what it must ask for. Whether any subscription changed."""
        changed = False
        for topic, types in self.get_topic_names_and_types():
            if topic in self._skipped or (self._exclude is not None and self._exclude.search(topic)):
                continue
            if not self.settings.include_hidden and any(part.startswith("_") for part in topic.split("/")):
                continue
            count = self.count_publishers(topic)
            known = self._recorded.get(topic)
            if count == 0 or (known is not None and known.publishers == count):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            offers = [offer_of(info.qos_profile) for info in infos]
            request = request_for(offers)
            if known is not None and known.request == request:
                known.publishers = count
                continue
            hashes = [str(i.topic_type_hash) for i in infos if i.topic_type_hash.version > 0]
            changed |= self._subscribe(topic, types[0], offers, request, count, known, hashes[0] if hashes else "")
        return changed

    def _subscribe(self, topic, type_name, offers, request, count, known, type_hash) -> bool:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        try:
            msg_type = message_class(type_name)
            channels = (
                known.channels
                if known is not None
                else [(sink, sink.add_topic(topic, type_name, offers, type_hash)) for sink in self.sinks]
            )
        except (DefinitionNotFound, ValueError, OSError) as err:  # an unknown type: said once
            self._skipped.add(topic)
            self.get_logger().warning(f"not recording {topic} ({type_name}): {err}")
            return False
        if known is not None:
            self._drain(known)
            self.destroy_subscription(known.subscription)
            self.get_logger().info(f"{topic}: publishers changed, subscription now {request}")
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.settings.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if request[0] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL
            if request[1] == "transient_local"
            else DurabilityPolicy.VOLATILE,
        )
        sub = self.create_subscription(msg_type, topic, lambda _msg: None, qos, raw=True)
        self._recorded[topic] = _Recorded(sub, channels, request, count)
        return True

    def _drain(self, rec: _Recorded) -> None:
        """Write every message waiting on one subscription."""
        handle, msg_type = rec.subscription.handle, rec.subscription.msg_type
        while (taken := handle.take_message(msg_type, True)) is not None:
            data, info = taken
            received, sent = info["received_timestamp"] or time.time_ns(), info["source_timestamp"] or None
            for sink, channel in rec.channels:
                sink.write(channel, data, received, sent)

    def run(self, stop) -> None:
        """Record until ``stop`` (a threading.Event) is set or the context shuts down."""
        import rclpy
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        period, batch = self.settings.discovery_period, self.settings.batch_period
        next_look, wait_set, subs = 0.0, None, []
        while not stop.is_set() and rclpy.ok():
            now = time.monotonic()
            if now >= next_look:
                if self.discover() or wait_set is None:
                    subs = list(self._recorded.values())
                    wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, self.context.handle)
                next_look = now + period
            timeout = min(0.2, max(next_look - time.monotonic(), 0.0))
            if not subs:
                time.sleep(timeout)
                continue
            wait_set.clear_entities()
            for rec in subs:
                wait_set.add_subscription(rec.subscription.handle)
            wait_set.wait(int(1e9 * timeout))
            ready = set(wait_set.get_ready_entities("subscription"))
            for rec in subs:
                if rec.subscription.handle.pointer in ready:
                    self._drain(rec)
            time.sleep(max(0.0, now + batch - time.monotonic()))  # let messages gather: fewer wake-ups
        for rec in subs:  # what arrived meanwhile
            self._drain(rec)

    def destroy_node(self) -> None:
        for sink in self.sinks:
            sink.close()
        wall, cpu = time.monotonic() - self._t0, time.process_time() - self._cpu0
        for sink in self.sinks:
            counts = {t: sink.counts[c] for t, c in sink.channels.items()}
            where = f"to {sink.path}" if sink is self.writer else f"to the live view (port {sink.port})"
            self.get_logger().info(f"wrote {sum(counts.values())} messages on {len(counts)} topics {where}")
        self.get_logger().info(f"cpu {cpu:.2f} s in {wall:.1f} s ({100 * cpu / max(wall, 1e-9):.1f} % of a core)")
        super().destroy_node()


def main(args=None) -> None:
    import rclpy

    stop = shutdown.init(args)
    node = None
    try:
        node = RecordNode()
        node.run(stop)
    except ValueError as err:  # a bad parameter: one line, exit code 2
        if node is not None:
            raise
        rclpy.logging.get_logger("wipe_record").fatal(f"bad parameter: {err}")
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
