"""The live view: a Foxglove WebSocket server (``foxglove-sdk``) streaming the graph's ROS 2
messages as they are, CDR bytes with their ``ros2msg`` definitions, so Foxglove decodes them as
it does from a ROS 2 bridge: the URDF from /robot_description, /tf, images, markers, grids,
paths, plots. /clock drives the view's time. No rclpy here: ``bringup.record_node`` hands over
the bytes it takes from each subscription, the same as it hands them to the MCAP writer.

Open it in Foxglove: *Open connection* -> *Foxglove WebSocket* -> ``ws://localhost:8765``, then
*Layouts* -> *Import from file* -> ``bringup/foxglove_layout.json``.
"""

from __future__ import annotations

import json
import struct
import threading
import time

import foxglove
from foxglove.websocket import Capability, ServerListener

from bringup.record import Offer, full_definition

CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


def clock_ns(data: bytes) -> int:
    """The time (ns) of a serialized rosgraph_msgs/Clock: a CDR header of 4 bytes, then sec, nanosec."""
    little = data[1] == 1  # encapsulation kind 0x0001: CDR little endian
    sec, nanosec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


class _Latch(ServerListener):
    """Sends a latched topic's last message again when a client subscribes (late joiners get
    /robot_description and /tf_static, as transient-local subscribers do in ROS)."""

    def __init__(self, view: LiveView):
        self.view = view

    def on_subscribe(self, client, channel) -> None:
        self.view.resend(channel.id)


class LiveView:
    """A Foxglove server on ``host:port``: ``add_topic`` once per topic (returns its channel id),
    then ``write`` each message's CDR bytes at its receive time (ns). ``close`` stops the server."""

    def __init__(self, port: int = 8765, host: str = "127.0.0.1", name: str = "table wiping"):
        self.server = foxglove.start_server(
            name=name, host=host, port=port, capabilities=[Capability.Time], server_listener=_Latch(self)
        )
        self.port = self.server.port
        self.channels: dict[str, int] = {}
        self.counts: dict[int, int] = {}
        self._channel: dict[int, foxglove.Channel] = {}
        self._latched: dict[int, tuple[bytes, int] | None] = {}
        self._clock: set[int] = set()
        self._lock = threading.Lock()
        self.closed = False

    def add_topic(
        self, topic: str, type_name: str, offers: list[Offer] = (), type_hash: str = "", definition: str | None = None
    ) -> int:
        """Advertise ``topic`` of ``type_name`` (definition from the installed files unless given)."""
        if topic in self.channels:
            raise ValueError(f"{topic} is already advertised")
        text = full_definition(type_name) if definition is None else definition
        schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=text.encode())
        metadata = {"topic_type_hash": type_hash} if type_hash else None
        channel = foxglove.Channel(topic, message_encoding="cdr", schema=schema, metadata=metadata)
        cid = channel.id()
        self.channels[topic], self._channel[cid], self.counts[cid] = cid, channel, 0
        if offers and all(o.durability == "transient_local" for o in offers):
            self._latched[cid] = None
        if type_name == CLOCK_TYPE:
            self._clock.add(cid)
        return cid

    def write(self, channel: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """One message on ``channel``; on /clock also the view's time."""
        self.counts[channel] += 1
        if channel in self._latched:
            with self._lock:
                self._latched[channel] = (data, log_time)
        self._channel[channel].log(data, log_time=log_time)
        if channel in self._clock:
            self.server.broadcast_time(clock_ns(data))

    def resend(self, channel: int) -> None:
        """Log a latched channel's last message again (a client just subscribed to it)."""
        with self._lock:
            last = self._latched.get(channel)
        if last is not None:
            self._channel[channel].log(last[0], log_time=last[1])

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.server.stop()


MESSAGE_DATA, TIME = 0x01, 0x02  # binary opcodes of the Foxglove WebSocket protocol


class Client:
    """A Foxglove WebSocket client (``websockets``) for tests and benchmarks: the JSON ops it
    received, binary messages as they come."""

    def __init__(self, port: int, timeout: float = 5.0):
        from websockets.sync.client import connect

        end = time.monotonic() + timeout
        while True:
            try:
                self._connection = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=1)
                self.ws = self._connection.__enter__()
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.05)
        self.ops: list[dict] = []

    def op(self, name: str, timeout: float = 5.0) -> dict:
        """The next JSON message with ``op`` = ``name`` (binary ones in between are dropped)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.ws.recv(timeout=max(end - time.monotonic(), 0.01))
            if isinstance(msg, str):
                self.ops.append(json.loads(msg))
                if self.ops[-1]["op"] == name:
                    return self.ops[-1]
        raise TimeoutError(f"no {name!r} within {timeout} s")

    def binary(self, opcode: int, timeout: float = 5.0) -> bytes:
        """The next binary message of ``opcode``, without its opcode byte."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.ws.recv(timeout=max(end - time.monotonic(), 0.01))
            if isinstance(msg, bytes) and msg[0] == opcode:
                return msg[1:]
        raise TimeoutError(f"no binary opcode {opcode} within {timeout} s")

    def channels(self, want: set[str], timeout: float = 5.0) -> dict[str, dict]:
        """Advertised channels by topic, once all of ``want`` are."""
        seen: dict[str, dict] = {}
        end = time.monotonic() + timeout
        while not want <= set(seen):
            for ch in self.op("advertise", timeout=max(end - time.monotonic(), 0.01))["channels"]:
                seen[ch["topic"]] = ch
        return seen

    def subscribe(self, channel_id: int, sub_id: int = 7) -> None:
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channel_id}]}))

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
