"""The project's ``ros2`` command: ros2cli's syntax and YAML output on rclpy's graph API.

There is no ros2cli on PyPI, so this is a compact re-implementation of the verbs a user of the
wiping demo needs (node, topic, service, action, interface, param). Everything on the wire is
plain ROS 2 (Fast DDS, the standard type names), so a real ROS 2 Jazzy installation talks to the
same nodes. This module holds the whole command-line syntax; each verb's work lives in the module
named by its command and is imported only when that verb runs, to keep start-up short.

Output is ros2cli's YAML, ``---`` after each echoed message. Arrays longer than
``--truncate-length`` (128) print as ``'<sequence type: uint8, length: 4096>'`` (an image's data)
and long strings end in ``...``; ``--full-length`` prints everything.

Errors (bad YAML, unknown type or field, absent service, wrong arguments) print one line on stderr
and exit non-zero: 1 for a failed command (and a goal that did not succeed), 2 for bad arguments,
130 when interrupted. Ctrl-C ends echo, hz and pub normally (exit 0) and cancels a running goal.
Set ``WIPE_ROS2CLI_DEBUG=1`` to get the traceback of an unexpected error instead.

Discovery: no daemon, so each command is a fresh participant; see graph.py for what that costs
and fastdds_discovery.xml for the Fast DDS setting that makes it fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from wipe_ros import rosenv

from .errors import CliError, catch_interrupts

TRUNCATE_LENGTH = 128  # message.TRUNCATE_LENGTH, repeated so `--help` imports no ROS module


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (usage stays available through -h)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} -h')\n")


def _verb(verbs, name: str, handler: str, help_: str) -> argparse.ArgumentParser:
    parser = verbs.add_parser(name, help=help_, description=help_)
    parser.set_defaults(handler=handler, prog=parser.prog)
    return parser


def _spin_time(p) -> None:
    p.add_argument(
        "--spin-time",
        type=float,
        default=None,
        metavar="S",
        help="listen to the graph exactly S seconds (default: a full listing listens ~3.3 s, "
        "one Fast DDS announcement period; a lookup stops once it found its target)",
    )


def _timeout(p, default: float | None, what: str) -> None:
    p.add_argument(
        "--timeout",
        type=float,
        default=default,
        metavar="S",
        help=f"{what} (default: {'wait for ever' if default is None else f'{default:g} s'})",
    )


def _list_verb(verbs, what: str, hidden: bool = True) -> None:
    """``ros2 <what> list [-t] [-c] [--include-hidden-<what>s]`` for topics, services and actions."""
    p = _verb(verbs, "list", f"{what}:list_", f"list the {what}s")
    p.add_argument("-t", "--show-types", action="store_true", help=f"print each {what}'s type")
    p.add_argument("-c", f"--count-{what}s", action="store_true", help=f"print only the number of {what}s")
    if hidden:
        p.add_argument(
            f"--include-hidden-{what}s",
            action="store_true",
            help=f"also hidden {what}s (a name part starting with '_')",
        )
    _spin_time(p)


def _qos(p) -> None:
    p.add_argument(
        "--qos-reliability",
        choices=("reliable", "best_effort"),
        help="default: reliable for pub; for echo/hz: matched to the publishers",
    )
    p.add_argument(
        "--qos-durability",
        choices=("volatile", "transient_local"),
        help="default: volatile for pub; for echo/hz: matched to the publishers",
    )
    p.add_argument("--qos-depth", type=int, default=10, metavar="N", help="queue depth (default 10)")


def _format(p) -> None:
    p.add_argument(
        "-l",
        "--truncate-length",
        type=int,
        default=TRUNCATE_LENGTH,
        metavar="N",
        help="arrays longer than N print as a summary such as '<sequence type: uint8, "
        f"length: 4096>', strings are cut with '...' (default {TRUNCATE_LENGTH})",
    )
    p.add_argument(
        "-f",
        "--full-length",
        "--no-truncate",
        action="store_true",
        help="print every element of every array and the whole of every string",
    )


def build_parser() -> argparse.ArgumentParser:
    root = _Parser(prog="ros2", description="ROS 2 command-line tools (the table-wiping project's own).")
    commands = root.add_subparsers(title="commands", metavar="<command>")

    def command(name: str, help_: str):
        parser = commands.add_parser(name, help=help_, description=help_)
        parser.set_defaults(command_parser=parser)
        return parser.add_subparsers(title="verbs", metavar="<verb>")

    # ros2 node
    verbs = command("node", "inspect ROS nodes")
    p = _verb(verbs, "list", "nodes:list_", "list the running nodes")
    p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with '_')")
    p.add_argument("-c", "--count-nodes", action="store_true", help="print only the number of nodes")
    _spin_time(p)
    p = _verb(verbs, "info", "nodes:info", "a node's publishers, subscribers, services and actions")
    p.add_argument("node_name", help="e.g. /planner")
    p.add_argument("--include-hidden", action="store_true", help="also hidden topics and services")
    _spin_time(p)

    # ros2 topic
    verbs = command("topic", "inspect and use topics")
    _list_verb(verbs, "topic")
    p = _verb(verbs, "info", "topic:info", "a topic's type and its publishers and subscriptions")
    p.add_argument("topic_name")
    p.add_argument("-v", "--verbose", action="store_true", help="each endpoint's node, GID and QoS")
    _spin_time(p)
    for name, handler, help_ in (
        ("echo", "topic:echo", "print the messages of a topic as YAML, '---' between"),
        ("hz", "topic:hz", "print a topic's publishing rate every second"),
    ):
        p = _verb(verbs, name, handler, help_)
        p.add_argument("topic_name")
        p.add_argument(
            "message_type", nargs="?", help="e.g. sensor_msgs/msg/Image (default: the publishers' type, from the graph)"
        )
        _qos(p)
        _timeout(p, None, "give up when no message came within S seconds")
    echo, hz = verbs.choices["echo"], verbs.choices["hz"]
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("--field", metavar="F", help="print only this field, e.g. pose.pose.position")
    echo.add_argument("--no-arr", action="store_true", help="print every array as a summary")
    echo.add_argument("--no-str", action="store_true", help="print every string as a summary")
    _format(echo)
    hz.add_argument(
        "-w", "--window", type=int, default=10000, metavar="N", help="average over the last N messages (default 10000)"
    )
    hz.add_argument("--count", type=int, default=0, metavar="N", help="exit after N reports (default: Ctrl-C)")
    p = _verb(verbs, "pub", "topic:pub", "publish a message given as YAML")
    p.add_argument("topic_name")
    p.add_argument("message_type", help="e.g. geometry_msgs/msg/Twist")
    p.add_argument(
        "values",
        nargs="?",
        default=None,
        help="the fields as YAML, e.g. '{linear: {x: 0.1}}'; "
        "'now' sets a builtin_interfaces/Time and 'auto' a std_msgs/Header to the current time",
    )
    p.add_argument("-r", "--rate", type=float, default=1.0, metavar="HZ", help="publishing rate (default 1 Hz)")
    p.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    p.add_argument("-t", "--times", type=int, default=0, metavar="N", help="publish N messages and exit")
    p.add_argument("-p", "--print", type=int, default=1, metavar="N", help="print every N-th message (0: none)")
    p.add_argument(
        "-w",
        "--wait-matching-subscriptions",
        type=int,
        default=None,
        metavar="N",
        help="wait for N matching subscriptions first (default 1 with --once/--times, else 0)",
    )
    p.add_argument(
        "--max-wait-time-secs",
        type=float,
        default=None,
        metavar="S",
        help="give up waiting for subscriptions after S seconds (default: wait for ever)",
    )
    p.add_argument(
        "--keep-alive",
        type=float,
        default=5.0,
        metavar="S",
        help="after the last message, wait up to S seconds for reliable subscriptions to "
        "acknowledge it: usually milliseconds, but a subscription that matched late "
        "gets it on the writer's next heartbeat, up to 3 s later (default 5 s)",
    )
    _qos(p)

    # ros2 service
    verbs = command("service", "inspect and call services")
    _list_verb(verbs, "service")
    p = _verb(verbs, "type", "service:type_", "print a service's type")
    p.add_argument("service_name")
    _spin_time(p)
    p = _verb(verbs, "find", "service:find", "list the services of a type")
    p.add_argument("type", help="e.g. std_srvs/srv/Trigger")
    p.add_argument("--include-hidden-services", action="store_true", help="also hidden services")
    _spin_time(p)
    p = _verb(verbs, "call", "service:call", "call a service with a request given as YAML")
    p.add_argument("service_name")
    p.add_argument("service_type", help="e.g. wipe_msgs/srv/PlanWipe")
    p.add_argument("values", nargs="?", default=None, help="the request's fields as YAML (default: all defaults)")
    _timeout(p, 5.0, "how long to wait for the service to appear")
    _format(p)

    # ros2 action
    verbs = command("action", "inspect actions and send goals")
    _list_verb(verbs, "action", hidden=False)
    p = _verb(verbs, "info", "action:info", "the nodes serving and using an action")
    p.add_argument("action_name")
    p.add_argument("-t", "--show-types", action="store_true", help="print the action's type")
    _spin_time(p)
    p = _verb(
        verbs,
        "send_goal",
        "action:send_goal",
        "send a goal given as YAML and wait for its result; Ctrl-C cancels the goal; exits 0 only when it SUCCEEDED",
    )
    p.add_argument("action_name")
    p.add_argument("action_type", help="e.g. wipe_msgs/action/WipeTable")
    p.add_argument("goal", nargs="?", default=None, help="the goal's fields as YAML (default: all defaults)")
    p.add_argument("-f", "--feedback", action="store_true", help="print the feedback messages")
    _timeout(p, 5.0, "how long to wait for the action server (and for a cancel)")

    # ros2 interface
    verbs = command("interface", "show the installed message, service and action definitions")
    p = _verb(verbs, "list", "interfaces:list_", "list every installed interface")
    p.add_argument("-m", "--only-msgs", action="store_true", help="only messages")
    p.add_argument("-s", "--only-srvs", action="store_true", help="only services")
    p.add_argument("-a", "--only-actions", action="store_true", help="only actions")
    _verb(verbs, "packages", "interfaces:packages", "list the packages that define interfaces")
    p = _verb(verbs, "package", "interfaces:package", "list the interfaces of one package")
    p.add_argument("package_name")
    p = _verb(verbs, "show", "interfaces:show", "print a definition, nested types expanded below their field")
    p.add_argument("type", help="e.g. wipe_msgs/srv/PlanWipe")
    p.add_argument("--all-comments", action="store_true", help="keep the comments of nested definitions too")
    p.add_argument("--no-comments", action="store_true", help="drop every comment")

    # ros2 param
    verbs = command("param", "list, get and set node parameters")
    p = _verb(verbs, "list", "param:list_", "list the parameters of one node, or of every node")
    p.add_argument("node_name", nargs="?")
    _spin_time(p)
    for name, handler, help_ in (
        ("get", "param:get", "print a parameter's value"),
        ("describe", "param:describe", "print a parameter's type, description and limits"),
        ("set", "param:set_", "set a parameter (the value is read as YAML: 1, 1.0, true, [1, 2], text)"),
    ):
        p = _verb(verbs, name, handler, help_)
        p.add_argument("node_name")
        p.add_argument("parameter_name")
        if name == "set":
            p.add_argument("value")
        if name == "get":
            p.add_argument("--hide-type", action="store_true", help="print only the value")
    p = _verb(verbs, "dump", "param:dump", "print a node's parameters as a parameter YAML file")
    p.add_argument("node_name")
    for p in verbs.choices.values():
        _timeout(p, 5.0, "how long to wait for the node's parameter services")
    return root


def _without_code_generator() -> None:
    """Generated message classes import ``rosidl_generator_py`` only for ``import_type_support``,
    but its ``__init__`` also imports the code generator (rosidl_parser's lark grammar: ~0.1 s of
    CPU, a sixth of a command's start-up). Register the package without running that ``__init__``."""
    import importlib.util

    spec = importlib.util.find_spec("rosidl_generator_py")
    if spec is None or "rosidl_generator_py" in sys.modules:
        return
    package = importlib.util.module_from_spec(spec)  # a package with its __path__, not executed
    sys.modules["rosidl_generator_py"] = package
    from rosidl_generator_py.import_type_support_impl import import_type_support

    package.import_type_support = import_type_support


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not hasattr(args, "handler"):  # `ros2` or `ros2 topic` alone: show what there is
        getattr(args, "command_parser", build_parser()).print_help()
        return 0
    module_name, function = args.handler.split(":")
    prog = args.prog
    rosenv.configure()  # the venv's ament index, localhost-only discovery unless the user set it
    _without_code_generator()
    catch_interrupts()  # Ctrl-C and SIGTERM end a command at its next wait (see errors.py)
    try:
        return importlib.import_module(f"{__package__}.{module_name}").__dict__[function](args)
    except CliError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `ros2 topic echo /x | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as e:  # noqa: BLE001 - a one-line error, never a traceback, for users
        if os.environ.get("WIPE_ROS2CLI_DEBUG"):
            raise
        print(
            f"{prog}: unexpected error: {type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
