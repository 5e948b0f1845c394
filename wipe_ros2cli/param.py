"""``ros2 param``: list, get, set, describe and dump, through each node's standard
rcl_interfaces parameter services (``<node>/list_parameters`` ...), as ros2cli does."""

from __future__ import annotations

from rcl_interfaces.msg import Parameter, ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import get_parameter_value, parameter_value_to_python

from .errors import CliError
from .graph import cli_node, executor_for, served_types, settle, spin_until_done, wait_for_server
from .interfaces import type_name
from .message import to_yaml
from .nodes import node_names

# ParameterType value -> (type word of `describe`, label of `get`)
_TYPES = {
    ParameterType.PARAMETER_BOOL: ("boolean", "Boolean value is"),
    ParameterType.PARAMETER_INTEGER: ("integer", "Integer value is"),
    ParameterType.PARAMETER_DOUBLE: ("double", "Double value is"),
    ParameterType.PARAMETER_STRING: ("string", "String value is"),
    ParameterType.PARAMETER_BYTE_ARRAY: ("byte array", "Byte values are"),
    ParameterType.PARAMETER_BOOL_ARRAY: ("boolean array", "Boolean values are"),
    ParameterType.PARAMETER_INTEGER_ARRAY: ("integer array", "Integer values are"),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ("double array", "Double values are"),
    ParameterType.PARAMETER_STRING_ARRAY: ("string array", "String values are"),
}


def _full(node_name: str) -> str:
    return node_name if node_name.startswith("/") else "/" + node_name


def _call(node, srv_type, node_name: str, suffix: str, timeout: float, **request):
    """Call ``<node_name>/<suffix>`` and return the response; a CliError when the node does not
    answer within ``timeout`` seconds."""
    service = f"{_full(node_name)}/{suffix}"
    client = node.create_client(srv_type, service)
    try:
        wait_for_server(
            client.service_is_ready,
            lambda: served_types(node, service, node.get_service_names_and_types_by_node),
            service,
            type_name(srv_type),
            "service",
            timeout,
        )
    except CliError:
        raise CliError(
            f"node '{_full(node_name)}' does not answer parameter requests ({service} "
            f"unavailable after {timeout:g} s; see 'ros2 node list')"
        ) from None
    future = client.call_async(srv_type.Request(**request))
    if not spin_until_done(executor_for(node), future, timeout):
        raise CliError(f"{service} did not answer within {timeout:g} s")
    return future.result()


def _names(node, node_name: str, timeout: float) -> list[str]:
    return sorted(_call(node, ListParameters, node_name, "list_parameters", timeout).result.names)


def _value(node, node_name: str, name: str, timeout: float):
    value = _call(node, GetParameters, node_name, "get_parameters", timeout, names=[name]).values
    if not value or value[0].type == ParameterType.PARAMETER_NOT_SET:
        raise CliError(f"parameter '{name}' is not set on node '{_full(node_name)}'")
    return value[0]


def list_(args) -> int:
    with cli_node() as node:
        if args.node_name:
            names = {_full(args.node_name): _names(node, args.node_name, args.timeout)}
        else:
            nodes = [
                n
                for n in settle(node, lambda: node_names(node), args.spin_time)
                if not n.rpartition("/")[2].startswith("_")
            ]
            names = {n: _names(node, n, args.timeout) for n in nodes}
    for node_name, params in names.items():
        if not args.node_name:
            print(f"{node_name}:")
        for param in params:
            print(f"  {param}")
    return 0


def get(args) -> int:
    with cli_node() as node:
        value = _value(node, args.node_name, args.parameter_name, args.timeout)
    python = parameter_value_to_python(value)
    shown = to_yaml(python, flow=True).strip() if isinstance(python, list) else python
    print(shown if args.hide_type else f"{_TYPES[value.type][1]}: {shown}")
    return 0


def set_(args) -> int:
    parameter = Parameter(name=args.parameter_name, value=get_parameter_value(args.value))
    with cli_node() as node:
        result = _call(
            node, SetParameters, args.node_name, "set_parameters", args.timeout, parameters=[parameter]
        ).results[0]
    if not result.successful:
        raise CliError(f"setting parameter failed: {result.reason or 'rejected by the node'}")
    print("Set parameter successful")
    return 0


def describe(args) -> int:
    with cli_node() as node:
        descriptor = _call(
            node, DescribeParameters, args.node_name, "describe_parameters", args.timeout, names=[args.parameter_name]
        ).descriptors[0]
    if descriptor.type == ParameterType.PARAMETER_NOT_SET:
        raise CliError(f"parameter '{args.parameter_name}' is not declared on node '{_full(args.node_name)}'")
    print(f"Parameter name: {descriptor.name}\n  Type: {_TYPES[descriptor.type][0]}")
    for label, text in (
        ("Description", descriptor.description),
        ("Additional constraints", descriptor.additional_constraints),
    ):
        if text:
            print(f"  {label}: {text}")
    ranges = [(r.from_value, r.to_value, r.step) for r in (*descriptor.floating_point_range, *descriptor.integer_range)]
    for low, high, step in ranges:
        print(f"  Range: [{low}, {high}]" + (f", step {step}" if step else ""))
    if descriptor.read_only:
        print("  Read only: true")
    return 0


def dump(args) -> int:
    """The node's parameters as a parameter file (``/node: ros__parameters: ...``), dotted names
    nested as in the YAML files bringup reads."""
    with cli_node() as node:
        names = _names(node, args.node_name, args.timeout)
        values = _call(node, GetParameters, args.node_name, "get_parameters", args.timeout, names=names).values
    tree: dict = {}
    for name, value in zip(names, values):
        *groups, leaf = name.split(".")
        branch = tree
        for group in groups:
            branch = branch.setdefault(group, {})
        branch[leaf] = parameter_value_to_python(value)
    print(to_yaml({_full(args.node_name): {"ros__parameters": tree}}), end="")
    return 0
