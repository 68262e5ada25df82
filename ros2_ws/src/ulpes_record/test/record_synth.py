"""Test helpers (no rclpy): build messages with rosbags' exact CDR serializer from the same
definitions the bag writer stores, and write synthetic bags with known contents."""
from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ulpes_record.bag_writer import message_definition

_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
          "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
          "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "float32": np.float32,
          "float64": np.float64}


class Messages:
    """A rosbags typestore filled from message_definition(); ``build(type, **values)`` fills
    every field not given with its zero value; ``cdr(type, **values)`` serializes it."""

    def __init__(self, *type_names: str):
        self.store = get_typestore(Stores.EMPTY)
        for name in type_names:
            self.store.register(get_types_from_msg(message_definition(name), name))

    def _value(self, desc, given):
        node, detail = desc
        if node == Nodetype.BASE:
            typ = detail[0]
            if given is not None:
                return given
            return "" if typ == "string" else (False if typ == "bool" else 0)
        if node == Nodetype.NAME:
            if given is None or isinstance(given, dict):
                return self.build(detail, **(given or {}))
            return given
        sub, length = detail
        if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY:
            if given is None:
                given = [0] * (length if node == Nodetype.ARRAY else 0)
            return np.array(given, dtype=_NUMPY[sub[1][0]])
        items = list(given or [])
        if node == Nodetype.ARRAY and not items:
            items = [None] * length
        return [self._value(sub, v) for v in items]

    def build(self, type_name: str, **values: Any):
        _consts, fields = self.store.fielddefs[type_name]
        unknown = set(values) - {f for f, _ in fields}
        if unknown:
            raise TypeError(f"{type_name} has no fields {sorted(unknown)}")
        kwargs = {f: self._value(desc, values.get(f)) for f, desc in fields}
        return self.store.types[type_name](**kwargs)

    def cdr(self, type_name: str, **values: Any) -> bytes:
        return bytes(self.store.serialize_cdr(self.build(type_name, **values), type_name))

    def decode(self, data: bytes, type_name: str):
        return self.store.deserialize_cdr(data, type_name)


def stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
