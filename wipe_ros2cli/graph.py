"""The CLI's own short-lived ROS node, and the graph waits and QoS rules its commands share.

There is no ros2 daemon here: each command starts a fresh node, so the ROS graph it sees fills in
as discovery proceeds. With Fast DDS's default settings a running participant often answers a new
one only at its next periodic announcement, so each other process shows up somewhere within
about 3 s, independently. Commands that wait for something definite (a publisher, a service, a
named node) poll for it and go on at once; complete listings listen for one full period. Processes
started with DISCOVERY_PROFILE (see fastdds_discovery.xml) announce every 0.5 s instead.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.validate_full_topic_name import validate_full_topic_name

from .errors import CliError, check_interrupt, pause

POLL_S = 0.01  # graph queries read a local cache: polling them this often costs nothing
from wipe_ros.rosenv import DISCOVERY_PROFILE  # noqa: E402

# A listing is complete after FULL_S (one participant announcement period, plus margin: 3 s by
# default, 0.5 s when this environment loads DISCOVERY_PROFILE, taken to be the graph's setting),
# once the graph has been quiet for QUIET_S and no endpoint's node is unknown; a lookup of one
# thing ends when it was found and the graph is quiet. MOST_S bounds a graph that keeps changing.
_FAST_ANNOUNCEMENTS = (
    Path(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "/nonexistent")).resolve() == DISCOVERY_PROFILE.resolve()
)
QUIET_S, FULL_S, MOST_S = 0.3, 1.6 if _FAST_ANNOUNCEMENTS else 3.3, 5.0  # 1.6: three 0.5 s announcement periods
# What rmw reports as an endpoint's node before that node's ros_discovery_info has arrived.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
is_hidden = topic_or_service_is_hidden


@contextmanager
def cli_node():
    """A ROS node for one command: hidden name ``_ros2cli_<pid>`` (``node list`` leaves it out),
    no parameter services and no /rosout, so it starts fast and adds nothing to the graph a user
    inspects. rclpy's signal handler is not installed: Ctrl-C is handled as errors.py says."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node(f"_ros2cli_{os.getpid()}", start_parameter_services=False, enable_rosout=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def executor_for(node: Node) -> SingleThreadedExecutor:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def spin_until_done(executor: SingleThreadedExecutor, future, timeout: float | None = None) -> bool:
    """Spin until ``future`` is done (True) or ``timeout`` seconds passed (False).

    Short waits, so that Ctrl-C is felt at once.
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    while not future.done():
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            return False
        executor.spin_once(timeout_sec=0.1 if left is None else min(0.1, left))
        check_interrupt()
    return True


def wait_until(predicate, timeout: float | None = None):
    """Poll ``predicate`` until it returns something truthy and return that; None after
    ``timeout`` seconds (None: wait for ever)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        result = predicate()
        if result:
            return result
        if deadline is not None and time.monotonic() >= deadline:
            return None
        pause(POLL_S)


def _names_pending(node: Node) -> bool:
    """True while some discovered endpoint's node name is unknown: its participant was found but
    not yet its ros_discovery_info (which names the nodes), so a listing would miss that node."""
    return any(
        info.node_name == _UNKNOWN_NODE
        for topic, _ in node.get_topic_names_and_types()
        for info in (*node.get_publishers_info_by_topic(topic), *node.get_subscriptions_info_by_topic(topic))
    )


def settle(node: Node, snapshot, spin_time: float | None = None, found=None):
    """The graph as ``snapshot()`` sees it once discovery has settled (see FULL_S); with
    ``spin_time``, after exactly that long (ros2cli's ``--spin-time``). With ``found(snapshot)``,
    as soon as that is true of a quiet graph: a lookup need not wait for the whole graph."""
    start = last_change = time.monotonic()
    current = snapshot()
    while True:
        now = time.monotonic()
        if spin_time is not None:
            if now - start >= spin_time:
                return current
        elif now - start >= MOST_S:
            return current
        elif (
            now - last_change >= QUIET_S
            and (now - start >= FULL_S or (found and found(current)))
            and not _names_pending(node)
        ):
            return current
        pause(POLL_S)
        latest = snapshot()
        if latest != current:
            current, last_change = latest, time.monotonic()


def full_name(name: str) -> str:
    """A topic, service or action name made absolute (the CLI node lives in '/') and validated."""
    name = name if name.startswith("/") else "/" + name
    try:
        validate_full_topic_name(name)
    except Exception as e:  # rclpy's InvalidTopicNameException and friends
        raise CliError(f"invalid name '{name}': {e}".splitlines()[0]) from None
    return name


_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_from_args(args, reliability: str = "reliable", durability: str = "volatile") -> QoSProfile:
    """The QoS given by --qos-reliability/--qos-durability/--qos-depth, with these defaults."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=args.qos_depth,
        reliability=_RELIABILITY[args.qos_reliability or reliability],
        durability=_DURABILITY[args.qos_durability or durability],
    )


def qos_for_publishers(args, infos) -> QoSProfile:
    """A subscription QoS that matches every publisher in ``infos`` (ros2cli's rule): reliable only
    if all of them are, transient-local (latched) only if all of them are. --qos-* options win."""
    all_reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    all_latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return qos_from_args(
        args, "reliable" if all_reliable else "best_effort", "transient_local" if all_latched else "volatile"
    )


def per_node(query, *args) -> list:
    """A per-node graph query; a node that left the graph between the listing and the query
    (rcl: "Failed to get ...") has nothing."""
    from rclpy.impl.implementation_singleton import rclpy_implementation

    try:
        return query(*args)
    except rclpy_implementation.RCLError:
        return []


def served_types(node: Node, name: str, servers_by_node) -> set[str]:
    """The types of the servers of service or action ``name`` (clients left out: the graph's
    plain names-and-types lists count them too), from ``servers_by_node(node_name, namespace)``."""
    return {
        t
        for node_name, ns in node.get_node_names_and_namespaces()
        for served, types in per_node(servers_by_node, node_name, ns)
        if served == name
        for t in types
    }


def wait_for_server(is_ready, served, name: str, type_str: str, what: str, timeout: float) -> None:
    """Wait until a ``what`` ('service' or 'action') server for ``name`` is ready, ``timeout``
    seconds at most. A server of another type (``served()``: the set of the types served) would
    never match in DDS: that is an error at once."""

    def ready():
        types = sorted(served())
        if types and type_str not in types:
            raise CliError(f"{what} '{name}' has type {', '.join(types)}, not {type_str}")
        return is_ready()

    if not wait_until(ready, timeout):
        raise CliError(f"{what} '{name}' is not available after {timeout:g} s (see 'ros2 {what} list')")


def print_listing(names_and_types, show_types: bool, include_hidden: bool, count: bool = False) -> None:
    """Print ``/name`` or ``/name [pkg/kind/Type]`` lines (or their count), hidden names left out
    unless asked."""
    entries = [(n, t) for n, t in sorted(names_and_types) if include_hidden or not is_hidden(n)]
    if count:
        print(len(entries))
        return
    for name, types in entries:
        print(f"{name} [{', '.join(types)}]" if show_types else name)
