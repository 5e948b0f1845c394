"""ROS messages to plain data and YAML (what ``echo`` prints) and back (what ``pub``, ``service
call`` and ``send_goal`` read), for every generated message type.

Hand-written on rosidl's Python introspection only (each class's ``get_fields_and_field_types()``
and ``SLOT_TYPES`` of rosidl_parser.definition types), because rosidl_runtime_py, which ros2cli
uses for this, is not published on PyPI.
"""

from __future__ import annotations

import importlib
import time

import yaml
from rosidl_parser.definition import (
    FLOATING_POINT_TYPES,
    INTEGER_TYPES,
    AbstractGenericString,
    AbstractNestedType,
    Array,
    BoundedSequence,
    NamespacedType,
)

from .errors import CliError
from .interfaces import type_name

# Strings and arrays longer than this print shortened unless --full-length (ros2cli's default).
TRUNCATE_LENGTH = 128
_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _fields(cls):
    """(name, type string, rosidl_parser type) of each field of a message class, in order."""
    return [
        (name, type_str, slot)
        for (name, type_str), slot in zip(cls.get_fields_and_field_types().items(), cls.SLOT_TYPES)
    ]


def _class_of(slot: NamespacedType):
    return getattr(importlib.import_module(".".join(slot.namespaces)), slot.name)


def _is_basic(slot) -> bool:
    return not isinstance(slot, (NamespacedType, AbstractGenericString, AbstractNestedType))


# --- message -> data --------------------------------------------------------------------------------


def _array_summary(type_str: str, length: int) -> str:
    # Type strings read 'double[36]' or 'sequence<uint8>' / 'sequence<uint8, 10>' (bounded).
    if type_str.startswith("sequence<"):
        return f"<sequence type: {type_str[len('sequence<') : -1]}, length: {length}>"
    return f"<array type: {type_str}>"


def _basic_to_data(value):
    if isinstance(value, bytes):  # octet (byte): one byte
        return value[0]
    return value.item() if hasattr(value, "item") else value  # numpy scalars -> builtins


def _value_to_data(value, type_str: str, slot, truncate_length: int | None, no_arr: bool, no_str: bool):
    if isinstance(slot, AbstractNestedType):
        if no_arr or (truncate_length is not None and len(value) > truncate_length):
            return _array_summary(type_str, len(value))
        if _is_basic(slot.value_type):
            items = value.tolist() if hasattr(value, "tolist") else list(value)
            return [_basic_to_data(v) for v in items]
        return [_value_to_data(v, "", slot.value_type, truncate_length, no_arr, no_str) for v in value]
    if isinstance(slot, NamespacedType):
        return to_data(value, truncate_length, no_arr, no_str)
    if isinstance(slot, AbstractGenericString):
        if no_str:
            return f"<string length: {len(value)}>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    return _basic_to_data(value)


def to_data(msg, truncate_length: int | None = TRUNCATE_LENGTH, no_arr: bool = False, no_str: bool = False) -> dict:
    """A message as a dict of builtins (nested dicts and lists), in field order.

    Arrays longer than ``truncate_length`` (None: never) become a summary string such as
    ``'<sequence type: uint8, length: 4096>'`` and strings are cut with ``...``; ``no_arr`` and
    ``no_str`` summarise every array and string.
    """
    return {
        name: _value_to_data(getattr(msg, name), type_str, slot, truncate_length, no_arr, no_str)
        for name, type_str, slot in _fields(type(msg))
    }


def to_yaml(data, flow: bool = False) -> str:
    """YAML text of plain data as ros2cli prints it (block style, floats as ``1.0``), ending in a
    newline; a bare scalar prints alone (no ``...`` end marker)."""
    text = yaml.dump(
        data, Dumper=_Dumper, sort_keys=False, default_flow_style=flow, allow_unicode=True, width=2**31 - 1
    )
    return text[:-4] if text.endswith("\n...\n") else text


# --- data -> message --------------------------------------------------------------------------------


def parse_yaml(text: str | None):
    """Plain data from YAML text given on the command line; a CliError on bad YAML."""
    if text is None:
        return None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise CliError(f"invalid YAML {text!r}: {getattr(e, 'problem', None) or e}{where}") from None


def _now_stamp(cls):
    sec, nanosec = divmod(time.time_ns(), 10**9)
    return cls(sec=sec, nanosec=nanosec)


def _int_range(typename: str) -> tuple[float, float]:
    """Bounds of an explicit-width integer type ('int8' ... 'uint64'; 'char' is uint8 in Python)."""
    if typename == "char":
        return 0, 255
    bits = int("".join(c for c in typename if c.isdigit()) or 0)
    if not bits:  # IDL-only 'long', 'short'...: left to the middleware
        return float("-inf"), float("inf")
    return (0, 2**bits - 1) if typename.startswith("u") else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)


def _basic_from_data(value, typename: str, path: str):
    def wrong(expected: str):
        return CliError(f"field '{path}': expected {expected}, got {value!r}")

    if typename == "boolean":
        if isinstance(value, bool) or value in (0, 1):
            return bool(value)
        raise wrong("true or false")
    if isinstance(value, bool):  # YAML true/false is not a number here
        raise wrong("a number")
    if typename in FLOATING_POINT_TYPES:
        try:  # also 'nan', 'inf' written as strings
            return float(value)
        except (TypeError, ValueError):
            raise wrong("a number") from None
    if typename == "octet":  # byte: rclpy holds it as a bytes object of length 1
        if isinstance(value, int) and 0 <= value <= 255:
            return bytes([value])
        if isinstance(value, bytes) and len(value) == 1:
            return value
        raise wrong("a byte value in 0..255")
    if typename in INTEGER_TYPES or typename == "char":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise wrong("an integer")
        # rclpy checks ranges only with ROS_PYTHON_CHECK_FIELDS set, and DDS would wrap silently.
        low, high = _int_range(typename)
        if not low <= value <= high:
            raise wrong(f"an integer in [{low}, {high}] ({typename})")
        return value
    raise wrong(f"a {typename}")  # wchar and other types with no YAML form


def _value_from_data(value, slot, path: str):
    if isinstance(slot, AbstractNestedType):
        if isinstance(value, (bytes, bytearray)):  # YAML !!binary, e.g. image data
            value = list(value)
        if not isinstance(value, list):
            raise CliError(f"field '{path}': expected a list, got {value!r}")
        if isinstance(slot, Array) and len(value) != slot.size:
            raise CliError(f"field '{path}': expected exactly {slot.size} elements, got {len(value)}")
        if isinstance(slot, BoundedSequence) and len(value) > slot.maximum_size:
            raise CliError(f"field '{path}': expected at most {slot.maximum_size} elements, got {len(value)}")
        return [_value_from_data(v, slot.value_type, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(slot, NamespacedType):
        cls = _class_of(slot)
        name = type_name(cls)
        # ros2cli's shorthands: 'now' for a builtin_interfaces/Time, 'auto' for a std_msgs/Header.
        if name == "builtin_interfaces/msg/Time" and value == "now":
            return _now_stamp(cls)
        if name == "std_msgs/msg/Header" and value == "auto":
            return cls(stamp=_now_stamp(_class_of(cls.SLOT_TYPES[0])))
        return from_data(cls, value, path + ".")
    if isinstance(slot, AbstractGenericString):
        if isinstance(value, (dict, list)) or value is None:
            raise CliError(f"field '{path}': expected a string, got {value!r}")
        value = str(value)
        if getattr(slot, "maximum_size", None) is not None and len(value) > slot.maximum_size:
            raise CliError(f"field '{path}': expected at most {slot.maximum_size} characters, got {len(value)}")
        return value
    return _basic_from_data(value, slot.typename, path)


def from_data(cls, data, path: str = ""):
    """A new ``cls`` message with the fields given in ``data`` (a dict as parsed from YAML; None or
    an empty dict gives the defaults). A CliError names the field on any mismatch."""
    msg = cls()
    if data is None:
        return msg
    if not isinstance(data, dict):
        where = f"field '{path[:-1]}'" if path else "the message"
        raise CliError(f"{where}: expected a mapping of {type_name(cls)} fields, got {data!r}")
    fields = {name: slot for name, _, slot in _fields(cls)}
    for key, value in data.items():
        if key not in fields:
            raise CliError(
                f"'{path}{key}' is not a field of {type_name(cls)} (its fields: {', '.join(fields) or 'none'})"
            )
        converted = _value_from_data(value, fields[key], f"{path}{key}")
        try:
            setattr(msg, key, converted)
        except (AssertionError, TypeError, ValueError) as e:  # rclpy's range and length checks
            raise CliError(f"field '{path}{key}': {e}") from None
    return msg


def field_reader(cls, field: str):
    """Check the dotted sub-field ``a.b.c`` (``echo --field``) against a message class, and return
    ``read(msg, truncate_length, no_arr, no_str)`` giving that field of a message as data."""
    parts = field.split(".")
    owner, slot, type_str = cls, None, ""
    for depth, part in enumerate(parts):
        if owner is None:
            raise CliError(
                f"invalid field '{field}': '{'.'.join(parts[:depth])}' is a {type_str}, which has no field '{part}'"
            )
        fields = {name: (t, s) for name, t, s in _fields(owner)}
        if part not in fields:
            raise CliError(
                f"invalid field '{field}': {type_name(owner)} has no field '{part}' (its fields: {', '.join(fields)})"
            )
        type_str, slot = fields[part]
        owner = _class_of(slot) if isinstance(slot, NamespacedType) else None

    def read(msg, truncate_length: int | None = TRUNCATE_LENGTH, no_arr: bool = False, no_str: bool = False):
        for part in parts:
            msg = getattr(msg, part)
        return _value_to_data(msg, type_str, slot, truncate_length, no_arr, no_str)

    return read
