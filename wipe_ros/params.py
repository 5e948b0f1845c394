"""ROS parameters declared from dataclasses: one source for each parameter's name, type, default
and description.

A node passes instances of its frozen config dataclasses (their values are the defaults); every
field becomes a parameter, a nested dataclass a dotted group (``admittance.mass``,
``safety.force_limit``), and the description is the field's docstring. :func:`read` builds the
configs back from the parameters; :func:`watch` refuses ``ros2 param set`` on the parameters read
only at start (with the reason) and on values of the wrong type, and calls back after every
accepted change so that the node applies it.

    python -m wipe_ros.params wipe_control.node     # prints the node's parameters (a Markdown table)
    python -m wipe_ros.params --all                 # every node's: docs/parameters.md
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import inspect
import re
import textwrap
from functools import lru_cache
from typing import Any, Callable, NamedTuple


class Spec(NamedTuple):
    name: str
    default: Any
    description: str


@lru_cache(maxsize=None)
def field_docs(cls) -> dict[str, str]:
    """The first sentence of the docstring under each field of a dataclass's source."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(b, ast.Expr)
            and isinstance(b.value, ast.Constant)
            and isinstance(b.value.value, str)
        ):
            docs[a.target.id] = re.split(r"(?<=[.])\s+(?=[A-Z])", " ".join(b.value.value.split()), maxsplit=1)[0]
    return docs


def specs(config, prefix: str = "") -> list[Spec]:
    """Every parameter of a config instance: nested dataclasses flattened to dotted names."""
    docs, out = field_docs(type(config)), []
    for f in _fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out += specs(value, f"{prefix}{f.name}.")
        else:
            out.append(Spec(prefix + f.name, value, docs.get(f.name, "")))
    return out


def _fields(config):
    """The fields that are parameters: all but those marked ``metadata={"parameter": False}``
    (set by the node from others)."""
    return [f for f in dataclasses.fields(config) if f.metadata.get("parameter", True)]


def to_ros(value):
    return list(value) if isinstance(value, tuple) else value


def from_ros(value, like):
    """A parameter's value in the type of the field's default (tuples for arrays)."""
    if isinstance(like, tuple):
        return tuple(float(v) if isinstance(like[0] if like else 0.0, float) else v for v in value)
    if isinstance(like, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def declare(node, *configs) -> None:
    """Declare every field of ``configs`` as a parameter of ``node`` (its default, its description)."""
    from rcl_interfaces.msg import ParameterDescriptor

    for config in configs:
        for spec in specs(config):
            node.declare_parameter(spec.name, to_ros(spec.default), ParameterDescriptor(description=spec.description))


def read(node, config, prefix: str = "", proposed: dict | None = None):
    """``config`` with every field replaced by its parameter's current value (or its ``proposed``
    one); the dataclasses' own checks (``__post_init__``) run on the result."""
    proposed = proposed or {}
    changes = {}
    for f in _fields(config):
        value, name = getattr(config, f.name), prefix + f.name
        if dataclasses.is_dataclass(value):
            changes[f.name] = read(node, value, f"{name}.", proposed)
        else:
            changes[f.name] = from_ros(proposed[name] if name in proposed else node.get_parameter(name).value, value)
    return dataclasses.replace(config, **changes)


def _type_error(spec: Spec, value) -> str | None:
    like = spec.default
    if isinstance(like, bool):
        ok = isinstance(value, bool)
    elif isinstance(like, (int, float)):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif isinstance(like, str):
        ok = isinstance(value, str)
    elif isinstance(like, tuple):
        ok = isinstance(value, (list, tuple)) and len(value) == len(like)
    else:
        ok = True
    return None if ok else f"{spec.name} must be like {to_ros(like)!r}, got {value!r}"


def watch(node, configs, on_change: Callable[[], None], static: tuple[str, ...] = ()) -> None:
    """Refuse a change of a ``static`` parameter (read once at start), of a value of the wrong
    type or one the config's own checks refuse, with the reason; call ``on_change`` after every
    accepted change."""
    from rcl_interfaces.msg import SetParametersResult

    by_name = {s.name: s for c in configs for s in specs(c)}

    def check(params):
        for p in params:
            if p.name in static:
                return SetParametersResult(
                    successful=False, reason=f"{p.name} is read once at start: restart the node to change it"
                )
            if p.name in by_name and (reason := _type_error(by_name[p.name], p.value)):
                return SetParametersResult(successful=False, reason=reason)
        proposed = {p.name: p.value for p in params}
        try:
            for config in configs:
                read(node, config, proposed=proposed)
        except (TypeError, ValueError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(lambda params: on_change())


NODES = {
    "wipe_sim": "wipe_sim.node",
    "wipe_perception": "wipe_perception.node",
    "wipe_planner": "wipe_planner.node",
    "wipe_trajopt": "wipe_trajopt.node",
    "wipe_control": "wipe_control.node",
    "wipe_executive": "wipe_planner.executive",
    "wipe_record": "bringup.record_node",
}
"""Every node of the graph: its name and module."""


def markdown(configs, static: tuple[str, ...] = ()) -> str:
    """The parameters as a Markdown table: name, default, description (``static``: read at start)."""
    rows = ["| parameter | default | description |", "| --- | --- | --- |"]
    for config in configs:
        for s in specs(config):
            note = " *(read at start)*" if s.name in static else ""
            rows.append(f"| `{s.name}` | `{to_ros(s.default)!r}` | {s.description}{note} |")
    return "\n".join(rows)


def document(nodes: dict[str, str] = NODES) -> str:
    """docs/parameters.md: every node's parameters, from its CONFIGS."""
    parts = [
        "# Node parameters",
        "",
        "Generated from the nodes' config dataclasses by `python -m wipe_ros.params --all > docs/parameters.md`",
        "(tests/bringup/test_params.py checks it is current). `ros2 param set` applies a change from the",
        "next call or goal; the parameters marked *read at start* refuse it (restart the node).",
    ]
    for name, module_name in nodes.items():
        module = importlib.import_module(module_name)
        parts += [
            "",
            f"## {name} (`python -m {module_name}`)",
            "",
            markdown(module.CONFIGS, getattr(module, "STATIC", ())),
        ]
    return "\n".join(parts) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description="Print a node's parameters (from its CONFIGS) as a Markdown table.")
    ap.add_argument("module", nargs="?", help="the node's module, e.g. wipe_control.node")
    ap.add_argument("--all", action="store_true", help="every node of the graph: docs/parameters.md")
    args = ap.parse_args()
    if args.all or not args.module:
        print(document(), end="")
    else:
        module = importlib.import_module(args.module)
        print(markdown(module.CONFIGS, getattr(module, "STATIC", ())))


if __name__ == "__main__":
    main()
