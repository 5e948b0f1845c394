"""Interface types by name: parse ``pkg/msg/Name``, import the generated Python class, and list or
show the installed definitions from the ament index (``share/ament_index/resource_index/
rosidl_interfaces`` and ``share/<pkg>/{msg,srv,action}/``).

No ROS node is needed here, so ``ros2 interface`` never starts one.
"""

from __future__ import annotations

import importlib
import os

from .errors import CliError

KINDS = ("msg", "srv", "action")
# What a generated class of each kind must have, so a stray module attribute is not taken for one.
_KIND_MARKERS = {
    "msg": ("get_fields_and_field_types",),
    "srv": ("Request", "Response"),
    "action": ("Goal", "Result", "Feedback"),
}


def split_type_name(name: str, kind: str | None = None) -> tuple[str, str | None, str]:
    """``pkg/msg/Name`` -> (pkg, 'msg', Name); ``pkg/Name`` -> (pkg, ``kind``, Name)."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return parts[0], kind, parts[1]
    if len(parts) == 3 and all(parts) and parts[1] in KINDS:
        return parts[0], parts[1], parts[2]
    raise CliError(f"invalid type name '{name}': expected pkg/msg/Name, pkg/srv/Name, pkg/action/Name or pkg/Name")


def load_type(name: str, kind: str | None = None):
    """Import the generated class of ``name``; ``kind`` (msg/srv/action) is required of it when given.

    ``pkg/Name`` takes ``kind``, or when that is None the first of msg, srv, action that exists.
    """
    pkg, named_kind, type_ = split_type_name(name, kind)
    if kind is not None and named_kind != kind:
        raise CliError(f"'{name}' is a {named_kind} type, but a {kind} type is needed here")
    for candidate in (named_kind,) if named_kind else KINDS:
        try:
            module = importlib.import_module(f"{pkg}.{candidate}")
        except ImportError:
            continue
        cls = getattr(module, type_, None)
        if cls is not None and all(hasattr(cls, m) for m in _KIND_MARKERS[candidate]):
            return cls
    raise CliError(
        f"unknown {named_kind or 'interface'} type '{pkg}/{named_kind or '*'}/{type_}'"
        " (is its package built and installed? see 'ros2 interface list')"
    )


def type_name(cls) -> str:
    """The ROS name of a generated class: ``std_msgs.msg._string.String`` -> ``std_msgs/msg/String``."""
    pkg, kind = cls.__module__.split(".")[:2]
    return f"{pkg}/{kind}/{cls.__name__}"


def list_interfaces() -> dict[str, list[str]]:
    """Every installed interface, by package: {pkg: ['msg/String', 'srv/SetBool', ...]}."""
    from ament_index_python.packages import get_resource, get_resources

    found = {}
    for pkg in sorted(get_resources("rosidl_interfaces")):
        content, _ = get_resource("rosidl_interfaces", pkg)
        # Each line is a file of the package relative to share/<pkg>: msg/X.idl and msg/X.msg.
        names = {
            os.path.splitext(line.strip())[0] for line in content.splitlines() if line.strip().split("/")[0] in KINDS
        }
        found[pkg] = sorted(names)
    return found


def _definition_path(pkg: str, kind: str | None, type_: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = get_package_share_directory(pkg)
    except PackageNotFoundError:
        raise CliError(f"unknown interface package '{pkg}' (see 'ros2 interface packages')") from None
    for candidate in (kind,) if kind else KINDS:
        path = os.path.join(share, candidate, f"{type_}.{candidate}")
        if os.path.isfile(path):
            return path
    raise CliError(f"unknown interface '{pkg}/{kind or '*'}/{type_}' (see 'ros2 interface package {pkg}')")


def _strip_comment(line: str) -> str:
    # .msg comments start with '#'; a '#' inside a quoted string default is not handled (rare).
    return line.split("#", 1)[0].rstrip()


def definition_text(name: str, all_comments: bool = False, no_comments: bool = False) -> str:
    """The .msg/.srv/.action text of ``name`` with each nested message type expanded below its
    field, indented by a tab per level (as ros2cli's ``interface show``).

    Nested definitions keep their comments only with ``all_comments``; ``no_comments`` drops all.
    """
    from rosidl_adapter.parser import Type

    pkg, kind, type_ = split_type_name(name)
    out: list[str] = []

    def expand(pkg_: str, text: str, depth: int) -> None:
        keep_comments = not no_comments and (depth == 0 or all_comments)
        for line in text.splitlines():
            content = _strip_comment(line)
            if not keep_comments:
                if not content.strip():
                    continue
                line = content
            out.append("\t" * depth + line)
            tokens = content.split()
            # A field is 'type name [default]'; a constant has '=' and a primitive type.
            if len(tokens) < 2 or tokens[0] == "---" or "=" in content:
                continue
            field_type = Type(tokens[0], context_package_name=pkg_)
            if not field_type.is_primitive_type():
                with open(_definition_path(field_type.pkg_name, "msg", field_type.type)) as f:
                    expand(field_type.pkg_name, f.read(), depth + 1)

    with open(_definition_path(pkg, kind, type_)) as f:
        expand(pkg, f.read(), 0)
    return "\n".join(out)


# --- ros2 interface ---------------------------------------------------------------------------------


def list_(args) -> int:
    wanted = {
        k for k, flag in (("msg", args.only_msgs), ("srv", args.only_srvs), ("action", args.only_actions)) if flag
    } or set(KINDS)
    everything = list_interfaces()
    for kind, title in (("msg", "Messages"), ("srv", "Services"), ("action", "Actions")):
        if kind in wanted:
            print(f"{title}:")
            for pkg, names in everything.items():
                for name in names:
                    if name.startswith(kind + "/"):
                        print(f"    {pkg}/{name}")
    return 0


def packages(args) -> int:
    for pkg in list_interfaces():
        print(pkg)
    return 0


def package(args) -> int:
    everything = list_interfaces()
    if args.package_name not in everything:
        raise CliError(f"unknown interface package '{args.package_name}' (see 'ros2 interface packages')")
    for name in everything[args.package_name]:
        print(f"{args.package_name}/{name}")
    return 0


def show(args) -> int:
    print(definition_text(args.type, all_comments=args.all_comments, no_comments=args.no_comments))
    return 0
