"""Deterministic messages with every field set to a non-default value, for any generated type
(from rosidl's Python introspection), so a round trip that drops or mangles a field shows."""

from __future__ import annotations

import importlib

from rosidl_parser.definition import (
    FLOATING_POINT_TYPES, AbstractGenericString, AbstractNestedType, Array, BoundedSequence, NamespacedType,
)

# Unbounded sequences get this many elements (fewer below nested sequences, to stay small).
SEQUENCE_LENGTH = 3


def _value(slot, k: int, depth: int):
    if isinstance(slot, AbstractNestedType):
        n = slot.size if isinstance(slot, Array) else SEQUENCE_LENGTH if depth < 2 else 1
        if isinstance(slot, BoundedSequence):
            n = min(n, slot.maximum_size)
        return [_value(slot.value_type, k + j, depth + 1) for j in range(n)]
    if isinstance(slot, NamespacedType):
        return sample(getattr(importlib.import_module(".".join(slot.namespaces)), slot.name), k, depth + 1)
    if isinstance(slot, AbstractGenericString):
        text = f"s{k}-\u00e9" if "WString" in type(slot).__name__ else f"s{k}: a string"
        return text[: slot.maximum_size] if getattr(slot, "maximum_size", None) else text
    name = slot.typename
    if name == "boolean":
        return True
    if name in FLOATING_POINT_TYPES:
        return k + 0.5  # exact in float32 too
    if name == "octet":
        return bytes([k % 250 + 1])
    return k % 100 + 1  # integers and char: non-zero, in range of every width


def sample(cls, k: int = 1, depth: int = 0):
    """A ``cls`` message whose every field differs from its default; ``k`` varies the values."""
    msg = cls()
    for i, (name, slot) in enumerate(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES)):
        setattr(msg, name, _value(slot, k + 7 * i, depth))
    return msg
