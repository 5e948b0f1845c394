"""``ros2 service``: list, type, find and call."""

from __future__ import annotations

from .errors import CliError
from .graph import (
    cli_node,
    executor_for,
    full_name,
    print_listing,
    served_types,
    settle,
    spin_until_done,
    wait_for_server,
)
from .interfaces import load_type, type_name
from .message import from_data, parse_yaml, to_data, to_yaml


def _services(args, found=None):
    with cli_node() as node:
        return settle(node, lambda: sorted(node.get_service_names_and_types()), args.spin_time, found)


def list_(args) -> int:
    print_listing(_services(args), args.show_types, args.include_hidden_services, args.count_services)
    return 0


def type_(args) -> int:
    service = full_name(args.service_name)
    types = dict(_services(args, found=lambda services: service in dict(services))).get(service)
    if not types:
        raise CliError(f"unknown service '{service}' (see 'ros2 service list')")
    print("\n".join(types))
    return 0


def find(args) -> int:
    wanted = type_name(load_type(args.type, "srv"))
    print_listing([(n, t) for n, t in _services(args) if wanted in t], False, args.include_hidden_services)
    return 0


def call(args) -> int:
    service = full_name(args.service_name)
    srv_type = load_type(args.service_type, "srv")
    request = from_data(srv_type.Request, parse_yaml(args.values))  # bad values fail before any wait
    with cli_node() as node:
        client = node.create_client(srv_type, service)
        print("waiting for service to become available...", flush=True)
        wait_for_server(
            client.service_is_ready,
            lambda: served_types(node, service, node.get_service_names_and_types_by_node),
            service,
            type_name(srv_type),
            "service",
            args.timeout,
        )
        print(f"requester: making request: {to_yaml(to_data(request), flow=True).strip()}\n", flush=True)
        future = client.call_async(request)
        spin_until_done(executor_for(node), future)
        print("response:")
        print(
            to_yaml(to_data(future.result(), truncate_length=None if args.full_length else args.truncate_length)),
            end="",
        )
    return 0
