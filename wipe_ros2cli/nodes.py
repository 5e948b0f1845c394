"""``ros2 node``: list and info."""

from __future__ import annotations

from rclpy.action import get_action_client_names_and_types_by_node, get_action_server_names_and_types_by_node

from .errors import CliError
from .graph import cli_node, is_hidden, per_node, settle


def _split(full: str) -> tuple[str, str]:
    """'/ns/name' -> ('name', '/ns')."""
    ns, _, name = full.rpartition("/")
    return name, ns or "/"


def node_names(node) -> list[str]:
    return sorted({(ns.rstrip("/") + "/" + name) for name, ns in node.get_node_names_and_namespaces()})


def list_(args) -> int:
    with cli_node() as node:
        names = settle(node, lambda: node_names(node), args.spin_time)
    names = [n for n in names if args.all or not _split(n)[0].startswith("_")]
    for line in [len(names)] if args.count_nodes else names:
        print(line)
    return 0


def info(args) -> int:
    full = args.node_name if args.node_name.startswith("/") else "/" + args.node_name
    name, ns = _split(full)
    sections = (
        ("Subscribers", lambda n: per_node(n.get_subscriber_names_and_types_by_node, name, ns)),
        ("Publishers", lambda n: per_node(n.get_publisher_names_and_types_by_node, name, ns)),
        ("Service Servers", lambda n: per_node(n.get_service_names_and_types_by_node, name, ns)),
        ("Service Clients", lambda n: per_node(n.get_client_names_and_types_by_node, name, ns)),
        ("Action Servers", lambda n: per_node(get_action_server_names_and_types_by_node, n, name, ns)),
        ("Action Clients", lambda n: per_node(get_action_client_names_and_types_by_node, n, name, ns)),
    )
    with cli_node() as node:
        if full not in settle(node, lambda: node_names(node), args.spin_time, found=lambda names: full in names):
            raise CliError(f"unknown node '{full}' (see 'ros2 node list')")
        found = [(title, sorted(query(node))) for title, query in sections]
    print(full)
    for title, entries in found:
        print(f"  {title}:")
        for entry, types in entries:
            if args.include_hidden or not is_hidden(entry):
                print(f"    {entry}: {', '.join(types)}")
    return 0
