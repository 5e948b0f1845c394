"""Recording a run to MCAP as `ros2 bag record -s mcap` does: every topic's serialized CDR bytes,
with the concatenated `.msg` definitions (profile ``ros2``, schema encoding ``ros2msg``) and the
publishers' QoS in each channel's ``offered_qos_profiles``, so `ros2 bag info`, Foxglove and the
``mcap`` readers open the file. No rclpy here: the node (``bringup.record_node``) hands over bytes.

Definitions come from the installed interface files (``share/<pkg>/msg/<Name>.msg`` of the ament
index, wipe_msgs' included), dependencies resolved recursively in rosbag2's order.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
# Types rosidl derives from an .action or .srv file:
# kind -> (sections of its file, {suffix: section}, {suffix: definition made from the others}).
_DERIVED = {
    "action": (
        3,
        {"_Goal": 0, "_Result": 1, "_Feedback": 2},
        {"_FeedbackMessage": "unique_identifier_msgs/UUID goal_id\n{base}_Feedback feedback\n"},
    ),
    "srv": (
        2,
        {"_Request": 0, "_Response": 1},
        {"_Event": "service_msgs/ServiceEventInfo info\n{base}_Request[<=1] request\n{base}_Response[<=1] response\n"},
    ),
}


class DefinitionNotFound(LookupError):
    """No installed interface file defines the type."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Name`` or ``pkg/Name`` (a msg) -> (pkg, kind, Name); ValueError otherwise."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(_NAME.match(p) for p in parts):
        raise ValueError(f"not a ROS type name: {type_name!r} (expected pkg/msg/Name)")
    return parts[0], parts[1], parts[2]


def _share(pkg: str) -> Path:
    """share/<pkg> of the ament index (AMENT_PREFIX_PATH; unset: this virtual environment's)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    if not os.environ.get("AMENT_PREFIX_PATH"):
        share = Path(sys.prefix) / "share" / pkg
        if share.is_dir():
            return share
        raise DefinitionNotFound(f"package {pkg!r} is not installed in {sys.prefix} (AMENT_PREFIX_PATH unset)")
    try:
        return Path(get_package_share_directory(pkg))
    except PackageNotFoundError:
        raise DefinitionNotFound(f"package {pkg!r} is not installed (AMENT_PREFIX_PATH)") from None


def _sections(path: Path, count: int) -> list[str]:
    """The ``---``-separated sections of an .srv (2) or .action (3) file."""
    if not path.is_file():
        raise DefinitionNotFound(f"no {path}")
    sections = re.split(r"^---[ \t]*$\n?", path.read_text(), flags=re.MULTILINE)
    if len(sections) != count:
        raise DefinitionNotFound(f"{path}: {len(sections)} sections, expected {count}")
    return sections


def definition_file_text(type_name: str) -> str:
    """The `.msg` text of one type (no dependencies): an installed ``.msg`` file, or the section
    of an ``.action``/``.srv`` file for the types derived from it (``X_Feedback``,
    ``X_FeedbackMessage`` (the action's feedback topic), ``X_Request``, ``X_Event``, ...)."""
    pkg, kind, name = split_type(type_name)
    share = _share(pkg)
    if kind == "msg":
        path = share / "msg" / f"{name}.msg"
        if not path.is_file():
            raise DefinitionNotFound(f"no {path}")
        return path.read_text()
    base, _, suffix = name.rpartition("_")
    suffix = "_" + suffix
    if kind in _DERIVED and base:
        count, sections, composed = _DERIVED[kind]
        path = share / kind / f"{base}.{kind}"
        if suffix in sections:
            return _sections(path, count)[sections[suffix]]
        if suffix in composed:
            _sections(path, count)  # the base type exists
            return composed[suffix].format(base=base)
    raise DefinitionNotFound(f"no interface file defines {type_name!r}")


def message_class(type_name: str):
    """The generated Python class of a message type, those derived from an action or a service
    included (``pkg/action/X_FeedbackMessage`` lives beside ``X``); DefinitionNotFound if none."""
    import importlib

    pkg, kind, name = split_type(type_name)
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
    except ImportError:
        raise DefinitionNotFound(f"no Python module {pkg}.{kind} (is {pkg} built?)") from None
    cls = getattr(module, name, None)
    base = getattr(module, name.rpartition("_")[0], None) if cls is None else None
    if base is not None:  # rosidl defines the derived types in the base type's private module
        cls = getattr(importlib.import_module(base.__module__), name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise DefinitionNotFound(f"no message class {type_name}")
    return cls


def dependencies(text: str, package: str) -> set[str]:
    """The non-primitive field types of a `.msg` text, as ``pkg/Name`` (a bare ``Name`` is of
    ``package``); constants, comments and array or bound suffixes are skipped."""
    found = set()
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        base = re.split(r"[\[<]", tokens[0], maxsplit=1)[0]
        if base in PRIMITIVES or base == "time" or base == "duration":
            continue
        parts = base.split("/")
        found.add(f"{package}/{base}" if len(parts) == 1 else f"{parts[0]}/{parts[-1]}")
    return found


def full_definition(type_name: str, read=definition_file_text) -> str:
    """The type's definition with every dependency below it, each after an 80-``=`` line and
    ``MSG: pkg/Name``: the ``ros2msg`` schema text rosbag2 writes (depth first, dependencies in
    sorted order, each once)."""
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth > 50:
            raise DefinitionNotFound(f"{type_name}: definitions nest deeper than 50 levels")
        text = read(name)
        pkg, kind, type_ = split_type(name)
        # A type derived from an action or service refers to its siblings by bare name.
        for dep in sorted(dependencies(text, pkg)):
            if dep not in seen:
                seen.add(dep)
                dep_pkg, dep_name = dep.split("/")
                sibling = (
                    kind in ("action", "srv") and dep_pkg == pkg and dep_name.startswith(type_.rpartition("_")[0] + "_")
                )
                lookup = f"{dep_pkg}/{kind}/{dep_name}" if sibling else dep
                text += f"\n{SEPARATOR}\nMSG: {dep}\n" + expand(lookup, depth + 1)
        return text

    return expand(type_name, 0)


@dataclass(frozen=True)
class Offer:
    """One publisher's QoS as the graph reports it (rclpy's TopicEndpointInfo.qos_profile): policy
    names as rmw spells them (``reliable``, ``best_effort``, ``transient_local``, ``volatile``, ...)
    and durations in nanoseconds (None: infinite)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "unknown"
    depth: int = 0
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int | None = None
    avoid_ros_namespace_conventions: bool = False


def request_for(offers: list[Offer]) -> tuple[str, str]:
    """(reliability, durability) a subscription needs to receive from every publisher, as rosbag2
    adapts it: reliable only if all offer reliable, transient local (latched messages delivered on
    joining) only if all offer it; no publishers: reliable, volatile."""
    if not offers:
        return "reliable", "volatile"
    reliable = all(o.reliability == "reliable" for o in offers)
    latched = all(o.durability == "transient_local" for o in offers)
    return ("reliable" if reliable else "best_effort"), ("transient_local" if latched else "volatile")


# RMW_DURATION_INFINITE as rosbag2 writes it (INT64_MAX ns).
_INFINITE = (9223372036, 854775807)


def _duration(ns: int | None) -> str:
    sec, nsec = _INFINITE if ns is None else divmod(int(ns), 1_000_000_000)
    return f"\n    sec: {sec}\n    nsec: {nsec}"


def qos_yaml(offers: list[Offer]) -> str:
    """``offered_qos_profiles`` channel metadata: the offers as the YAML list rosbag2 (version 9+,
    policy names as strings) writes and `ros2 bag play` reads back."""
    if not offers:
        return "[]"
    rows = []
    for o in offers:
        rows.append(
            f"- history: {o.history}\n  depth: {o.depth}\n  reliability: {o.reliability}\n"
            f"  durability: {o.durability}\n  deadline:{_duration(o.deadline_ns)}\n"
            f"  lifespan:{_duration(o.lifespan_ns)}\n  liveliness: {o.liveliness}\n"
            f"  liveliness_lease_duration:{_duration(o.liveliness_lease_duration_ns)}\n"
            f"  avoid_ros_namespace_conventions: {str(o.avoid_ros_namespace_conventions).lower()}"
        )
    return "\n".join(rows)


def offers_from_yaml(text: str) -> list[Offer]:
    """The offers of an ``offered_qos_profiles`` text (rosbag2's YAML; integer policies of old bags
    read as rmw's enum values); durations are not read back."""
    import yaml

    names = {
        "reliability": {1: "reliable", 2: "best_effort"},
        "durability": {1: "transient_local", 2: "volatile"},
        "history": {1: "keep_last", 2: "keep_all"},
    }
    out = []
    for row in yaml.safe_load(text) or []:
        fields = {k: names[k].get(row[k], "unknown") if isinstance(row.get(k), int) else row.get(k) for k in names}
        out.append(Offer(depth=int(row.get("depth", 0)), **{k: v for k, v in fields.items() if v is not None}))
    return out


COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class BagWriter:
    """An MCAP file of ROS 2 messages: ``add_topic`` once per topic (its schema registered once per
    type), then ``write`` each message's CDR bytes with its receive and publish times (ns since the
    Unix epoch). ``close`` writes the summary (statistics, indexes) that readers seek to."""

    def __init__(self, path: str | os.PathLike, compression: str = "zstd", chunk_size: int = 1 << 20):
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSION[compression])
        self._writer.start(profile="ros2", library="table-wiping bringup.record")
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts: dict[int, int] = {}
        self.closed = False

    def add_topic(
        self,
        topic: str,
        type_name: str,
        offers: list[Offer] = (),
        type_hash: str = "",
        definition: str | None = None,
    ) -> int:
        """Register ``topic`` of ``type_name`` (its definition read from the installed files unless
        given; ``type_hash`` as ``RIHS01_<hex>``, rosbag2's ``topic_type_hash``); returns its
        channel id. A topic is added once; DefinitionNotFound if no definition."""
        if topic in self.channels:
            raise ValueError(f"{topic} is already recorded")
        if type_name not in self._schemas:
            text = full_definition(type_name) if definition is None else definition
            self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", text.encode())
        metadata = {"offered_qos_profiles": qos_yaml(list(offers))}
        if type_hash:
            metadata["topic_type_hash"] = type_hash
        channel = self._writer.register_channel(topic, "cdr", self._schemas[type_name], metadata=metadata)
        self.channels[topic] = channel
        self.counts[channel] = 0
        return channel

    def write(self, channel: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """One message on ``channel``: its serialized bytes, received at ``log_time`` (ns)."""
        self.counts[channel] += 1
        self._writer.add_message(
            channel,
            log_time=log_time,
            data=data,
            publish_time=log_time if publish_time is None else publish_time,
            sequence=self.counts[channel],
        )

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.finish()
            self._file.close()
