"""``ros2 topic``: list, info, echo, hz and pub."""

from __future__ import annotations

import statistics
import sys
import time
from collections import deque

from rclpy.duration import Duration

from .errors import CliError, check_interrupt, pause
from .graph import (
    cli_node,
    executor_for,
    full_name,
    print_listing,
    qos_for_publishers,
    qos_from_args,
    settle,
    wait_until,
)
from .interfaces import load_type, type_name
from .message import field_reader, from_data, parse_yaml, to_data, to_yaml


def _format_options(args) -> dict:
    return {
        "truncate_length": None if args.full_length else args.truncate_length,
        "no_arr": args.no_arr,
        "no_str": args.no_str,
    }


def list_(args) -> int:
    with cli_node() as node:
        topics = settle(node, lambda: sorted(node.get_topic_names_and_types()), args.spin_time)
    print_listing(topics, args.show_types, args.include_hidden_topics, args.count_topics)
    return 0


def info(args) -> int:
    topic = full_name(args.topic_name)
    with cli_node() as node:
        types, pubs, subs = settle(
            node,
            lambda: (
                sorted(t for n, types in node.get_topic_names_and_types() if n == topic for t in types),
                node.get_publishers_info_by_topic(topic),
                node.get_subscriptions_info_by_topic(topic),
            ),
            args.spin_time,
            found=lambda snapshot: snapshot[0],
        )
    if not types:
        raise CliError(f"unknown topic '{topic}' (see 'ros2 topic list')")
    sep = "\n" if args.verbose else ""
    print(f"Type: {', '.join(types)}{sep}")
    for title, endpoints in (("Publisher", pubs), ("Subscription", subs)):
        print(f"{title} count: {len(endpoints)}{sep}")
        for endpoint in endpoints if args.verbose else []:
            print(f"{endpoint}\n")
    return 0


def _wait_for_publishers(node, topic: str, wanted_type, timeout: float | None):
    """Wait until ``topic`` has a publisher; return (message class, publisher infos).

    The type comes from the graph unless given; a given type that differs from the publishers'
    would never match in DDS, so it is an error rather than a silent wait.
    """
    start = time.monotonic()
    told = False

    def publishers():
        nonlocal told
        if not told and timeout is None and time.monotonic() - start > 1.0:  # a hint, for ever-waits
            print(f"waiting for a publisher on '{topic}'...", file=sys.stderr, flush=True)
            told = True
        return node.get_publishers_info_by_topic(topic)

    infos = wait_until(publishers, timeout)
    if not infos:
        raise CliError(f"no publisher on '{topic}' within {timeout:g} s (see 'ros2 topic list')")
    types = sorted({i.topic_type for i in infos})
    if wanted_type is not None:
        if type_name(wanted_type) not in types:
            raise CliError(f"topic '{topic}' carries {', '.join(types)}, not {type_name(wanted_type)}")
        return wanted_type, infos
    if len(types) > 1:
        raise CliError(f"topic '{topic}' has publishers of several types ({', '.join(types)}): name one")
    return load_type(types[0], "msg"), infos


def _remaining(start: float, timeout: float | None) -> float | None:
    return None if timeout is None else max(0.0, timeout - (time.monotonic() - start))


def echo(args) -> int:
    topic = full_name(args.topic_name)
    wanted = load_type(args.message_type, "msg") if args.message_type else None
    if wanted is not None and args.field:
        field_reader(wanted, args.field)  # a bad --field fails before any waiting
    fmt = _format_options(args)
    start = time.monotonic()
    with cli_node() as node:
        msg_type, infos = _wait_for_publishers(node, topic, wanted, args.timeout)
        read = field_reader(msg_type, args.field) if args.field else to_data
        received = 0

        def on_message(msg):
            nonlocal received
            received += 1
            sys.stdout.write(to_yaml(read(msg, **fmt)) + "---\n")
            sys.stdout.flush()

        node.create_subscription(msg_type, topic, on_message, qos_for_publishers(args, infos))
        executor = executor_for(node)
        try:
            while not (args.once and received):
                left = _remaining(start, args.timeout)
                if not received and left == 0.0:
                    raise CliError(f"no message on '{topic}' within {args.timeout:g} s")
                executor.spin_once(timeout_sec=0.1 if left is None else min(0.1, left))
                check_interrupt()
        except KeyboardInterrupt:
            pass
    return 0


def hz(args) -> int:
    topic = full_name(args.topic_name)
    wanted = load_type(args.message_type, "msg") if args.message_type else None
    start = time.monotonic()
    with cli_node() as node:
        msg_type, infos = _wait_for_publishers(node, topic, wanted, args.timeout)
        arrivals: deque[float] = deque(maxlen=args.window + 1)  # window intervals need one more stamp
        # Raw: only arrival times matter, so skip deserialising (cheap for images at camera rate).
        node.create_subscription(
            msg_type, topic, lambda _: arrivals.append(time.monotonic()), qos_for_publishers(args, infos), raw=True
        )
        executor = executor_for(node)
        reports, next_report, last_seen = 0, time.monotonic() + 1.0, None
        try:
            while not (args.count and reports >= args.count):
                executor.spin_once(timeout_sec=min(0.1, max(0.0, next_report - time.monotonic())))
                check_interrupt()
                if time.monotonic() < next_report:
                    continue
                next_report += 1.0
                if not arrivals:
                    left = _remaining(start, args.timeout)
                    if left == 0.0:
                        raise CliError(f"no message on '{topic}' within {args.timeout:g} s")
                    continue
                if arrivals[-1] == last_seen:
                    print("no new messages", flush=True)
                    continue
                last_seen = arrivals[-1]
                stamps = list(arrivals)
                periods = [b - a for a, b in zip(stamps, stamps[1:])]
                if periods:
                    mean = statistics.fmean(periods)
                    print(
                        f"average rate: {1.0 / mean:.3f}\n\tmin: {min(periods):.3f}s max: {max(periods):.3f}s "
                        f"std dev: {statistics.pstdev(periods):.5f}s window: {len(stamps)}",
                        flush=True,
                    )
                    reports += 1
        except KeyboardInterrupt:
            pass
    return 0


def pub(args) -> int:
    topic = full_name(args.topic_name)
    msg_type = load_type(args.message_type, "msg")
    values = parse_yaml(args.values)
    msg = from_data(msg_type, values)  # bad values fail before the node starts
    times = 1 if args.once else args.times
    wait_for = args.wait_matching_subscriptions
    if wait_for is None:
        wait_for = 1 if times else 0
    if args.rate <= 0:
        raise CliError(f"--rate must be positive, got {args.rate:g}")
    with cli_node() as node:
        publisher = node.create_publisher(msg_type, topic, qos_from_args(args))
        print("publisher: beginning loop", flush=True)
        if wait_for:
            print(f"Waiting for at least {wait_for} matching subscription(s)...", flush=True)
            if not wait_until(lambda: publisher.get_subscription_count() >= wait_for, args.max_wait_time_secs):
                raise CliError(
                    f"fewer than {wait_for} subscription(s) on '{topic}' after {args.max_wait_time_secs:g} s"
                )
        count, next_time = 0, time.monotonic()
        try:
            while True:
                publisher.publish(msg)
                count += 1
                if args.print and count % args.print == 0:
                    print(f"publishing #{count}: {to_yaml(to_data(msg), flow=True).strip()}\n", flush=True)
                if times and count >= times:
                    break
                next_time += 1.0 / args.rate
                pause(next_time - time.monotonic())
                msg = from_data(msg_type, values)  # again, so 'now' and 'auto' stamps advance
            # Reliable delivery: return as soon as every subscription acknowledged, within keep-alive.
            publisher.wait_for_all_acked(Duration(seconds=args.keep_alive))
        except KeyboardInterrupt:
            pass
    return 0
