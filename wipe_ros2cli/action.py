"""``ros2 action``: list, info and send_goal (with feedback, and a cancel on Ctrl-C)."""

from __future__ import annotations

import sys
import textwrap

from action_msgs.msg import GoalStatus
from rclpy.action import (
    ActionClient,
    get_action_client_names_and_types_by_node,
    get_action_names_and_types,
    get_action_server_names_and_types_by_node,
)

from .errors import CliError
from .graph import (
    cli_node,
    executor_for,
    full_name,
    per_node,
    print_listing,
    served_types,
    settle,
    spin_until_done,
    wait_for_server,
)
from .interfaces import load_type, type_name
from .message import from_data, parse_yaml, to_data, to_yaml

_STATUS = {v: k[len("STATUS_") :] for k, v in vars(GoalStatus).items() if k.startswith("STATUS_")}


def list_(args) -> int:
    with cli_node() as node:
        actions = settle(node, lambda: sorted(get_action_names_and_types(node)), args.spin_time)
    print_listing(actions, args.show_types, True, args.count_actions)
    return 0


def info(args) -> int:
    """Action clients and servers of one action, by node (as ros2cli's ``action info``)."""
    action = full_name(args.action_name)

    def snapshot():
        nodes = node.get_node_names_and_namespaces()
        users = {}
        for title, query in (
            ("clients", get_action_client_names_and_types_by_node),
            ("servers", get_action_server_names_and_types_by_node),
        ):
            users[title] = sorted(
                (ns.rstrip("/") + "/" + name, types)
                for name, ns in nodes
                for n, types in per_node(query, node, name, ns)
                if n == action
            )
        return users

    with cli_node() as node:
        users = settle(node, snapshot, args.spin_time, found=lambda u: u["servers"] or u["clients"])
    if not users["clients"] and not users["servers"]:
        raise CliError(f"unknown action '{action}' (see 'ros2 action list')")
    print(f"Action: {action}")
    for title in ("clients", "servers"):
        print(f"Action {title}: {len(users[title])}")
        for name, types in users[title]:
            print(f"    {name} [{', '.join(types)}]" if args.show_types else f"    {name}")
    return 0


def _block(title: str, msg) -> None:
    print(f"{title}:\n{textwrap.indent(to_yaml(to_data(msg)), '    ')}", flush=True)


def send_goal(args) -> int:
    action = full_name(args.action_name)
    action_type = load_type(args.action_type, "action")
    goal = from_data(action_type.Goal, parse_yaml(args.goal))  # bad values fail before any wait
    with cli_node() as node:
        client = ActionClient(node, action_type, action)
        executor = executor_for(node)
        print("Waiting for an action server to become available...", flush=True)
        servers_by_node = lambda name, ns: get_action_server_names_and_types_by_node(node, name, ns)  # noqa: E731
        wait_for_server(
            client.server_is_ready,
            lambda: served_types(node, action, servers_by_node),
            action,
            type_name(action_type),
            "action",
            args.timeout,
        )
        _block("Sending goal", goal)
        on_feedback = (lambda fb: _block("Feedback", fb.feedback)) if args.feedback else None
        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        interrupted = False
        try:
            spin_until_done(executor, sent)
        except KeyboardInterrupt:  # Ctrl-C before the acceptance arrived: still cancel the goal
            interrupted = True
            if not spin_until_done(executor, sent, args.timeout):
                return 130
        handle = sent.result()
        if not handle.accepted:
            raise CliError(f"the goal was rejected by the server of '{action}'")
        print(f"Goal accepted with ID: {bytes(handle.goal_id.uuid).hex()}\n", flush=True)
        result = handle.get_result_async()
        try:
            if interrupted:
                raise KeyboardInterrupt
            spin_until_done(executor, result)
        except KeyboardInterrupt:
            print("Canceling goal...", file=sys.stderr, flush=True)
            spin_until_done(executor, handle.cancel_goal_async(), args.timeout)
            if not spin_until_done(executor, result, args.timeout):
                return 130
        _block("Result", result.result().result)
        status = _STATUS.get(result.result().status, str(result.result().status))
        print(f"Goal finished with status: {status}")
    return 0 if status == "SUCCEEDED" else 1
