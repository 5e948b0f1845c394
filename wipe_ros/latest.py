"""The newest message of a high-rate topic, taken when asked instead of in a callback per message.

The executive needs only the stamp of the latest /joint_states (120 Hz), to check it before a
wipe and for /diagnostics; a callback per message on its multi-threaded executor cost 14 % of a
core (benchmarks/bench_health.py). Here a depth-1 reader on a hidden helper node that no executor
spins keeps the newest sample in the middleware, and :meth:`LatestReader.take` reads it (the way
``rclpy.wait_for_message`` takes its message).
"""

from __future__ import annotations

import threading

from rclpy.node import Node


class LatestReader:
    """The newest message on ``topic`` of ``node``'s context, read with :meth:`take`."""

    def __init__(self, node: Node, msg_type, topic: str):
        name = f"_{node.get_name()}_latest_{topic.strip('/').replace('/', '_')}"  # hidden: a leading underscore
        self._node = Node(name, context=node.context, start_parameter_services=False, enable_rosout=False)
        self._type = msg_type
        self._subscription = self._node.create_subscription(msg_type, topic, lambda _: None, 1)
        self._lock = threading.Lock()
        self._msg, self._sequence = None, None

    def take(self):
        """(the newest message, or the last one taken when none is newer, None before the first;
        how many arrived since the last take, from the publisher's sequence numbers: 1 when unknown)."""
        with self._lock:
            taken = self._subscription.handle.take_message(self._type, False)
            if taken is None:
                return self._msg, 0
            self._msg, info = taken
            sequence = info.get("publication_sequence_number")
            new = sequence - self._sequence if sequence and self._sequence and sequence > self._sequence else 1
            self._sequence = sequence
            return self._msg, new

    def destroy(self) -> None:
        self._node.destroy_node()
