"""The recorder node: every topic of the graph into one MCAP file (``bringup.record.BagWriter``).

    python -m bringup.record_node --ros-args -p output:=out/run.mcap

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
    """Path of the MCAP file written (its folder is created; an existing file is replaced)."""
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

    def __post_init__(self):
        if self.discovery_period <= 0:
            raise ValueError(f"discovery_period must be > 0 s, got {self.discovery_period}")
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


class RecordNode(Node):
    def __init__(self):
        super().__init__("wipe_record")
        params.declare(self, *CONFIGS)
        self.settings = params.read(self, RecordSettings())
        self.writer = BagWriter(self.settings.output, compression=self.settings.compression)
        self._exclude = re.compile(self.settings.exclude) if self.settings.exclude else None
        self._subs: dict[str, tuple[object, tuple[str, str], int]] = {}  # topic -> (sub, request, publishers)
        self._skipped: set[str] = set()
        self.get_logger().info(f"recording every topic to {self.writer.path}")
        self.discover()
        self.create_timer(self.settings.discovery_period, self.discover)

    def discover(self) -> None:
        """Subscribe to each new topic with a publisher; remake a subscription whose publishers changed."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._skipped or (self._exclude is not None and self._exclude.search(topic)):
                continue
            if not self.settings.include_hidden and any(part.startswith("_") for part in topic.split("/")):
                continue
            count = self.count_publishers(topic)
            known = self._subs.get(topic)
            if count == 0 or (known is not None and known[2] == count):
                continue
            offers = [offer_of(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
            request = request_for(offers)
            if known is not None and known[1] == request:
                self._subs[topic] = (known[0], request, count)
                continue
            self._subscribe(topic, types[0], offers, request, count, known)

    def _subscribe(self, topic, type_name, offers, request, count, known) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        try:
            msg_type = message_class(type_name)
            channel = self.writer.channels.get(topic)
            if channel is None:
                channel = self.writer.add_topic(topic, type_name, offers)
        except (DefinitionNotFound, ValueError, OSError) as err:  # an unknown type: said once
            self._skipped.add(topic)
            self.get_logger().warning(f"not recording {topic} ({type_name}): {err}")
            return
        if known is not None:
            self.destroy_subscription(known[0])
            self.get_logger().info(f"{topic}: publishers changed, subscription now {request}")
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.settings.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if request[0] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL
            if request[1] == "transient_local"
            else DurabilityPolicy.VOLATILE,
        )
        write = self.writer.write

        def on_message(data: bytes, info: dict, channel=channel) -> None:
            write(channel, data, info["received_timestamp"] or time.time_ns(), info["source_timestamp"] or None)

        sub = self.create_subscription(msg_type, topic, on_message, qos, raw=True)
        self._subs[topic] = (sub, request, count)

    def destroy_node(self) -> None:
        self.writer.close()
        counts = {t: self.writer.counts[c] for t, c in self.writer.channels.items()}
        self.get_logger().info(f"wrote {sum(counts.values())} messages on {len(counts)} topics to {self.writer.path}")
        super().destroy_node()


def main(args=None) -> None:
    shutdown.run_node(RecordNode, args, bad_parameters="wipe_record")


if __name__ == "__main__":
    main()
