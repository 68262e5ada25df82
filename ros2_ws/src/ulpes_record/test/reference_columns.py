"""Test helpers (no rclpy): the columns a bag's topic should have, from an independent decoder.

The messages are decoded by rosbags (its own CDR deserializer, from the definitions stored in the
bag) and flattened here by the naming ``Bag.columns`` documents: ``field.sub``, arrays indexed
``name[i]``, Time/Duration as float seconds, NaN (numbers) or '' (strings) where a message had
fewer elements than another. :func:`assert_columns_match` compares value for value: floats bit
for bit (a float32 widened to float64 as any float32 is), so NaN payloads and -0.0 count.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

_TIME = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")
_NOT_FIELDS = ("__msgtype__", "structure_needs_at_least_one_member")


def flatten(msg, prefix: str = "", out: dict | None = None) -> dict:
    """A rosbags message -> {column name: Python or numpy scalar}."""
    out = {} if out is None else out
    if dataclasses.is_dataclass(msg):
        if getattr(msg, "__msgtype__", "") in _TIME:
            out[prefix] = (msg.sec * 1_000_000_000 + msg.nanosec) / 1e9
            return out
        for f in dataclasses.fields(msg):
            # rosbags' dataclasses carry the constants (upper case in ROS) as fields too, and
            # an empty message a placeholder member.
            if f.name in _NOT_FIELDS or f.name.isupper():
                continue
            flatten(getattr(msg, f.name), f"{prefix}.{f.name}" if prefix else f.name, out)
        return out
    if isinstance(msg, (list, tuple, np.ndarray)):
        for i, item in enumerate(msg):
            flatten(item, f"{prefix}[{i}]", out)
        return out
    out[prefix] = msg
    return out


def read_with_rosbags(folder) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(log time ns, rosbags message), ...]} in the bag's order."""
    store = get_typestore(Stores.EMPTY)
    out: dict[str, list] = {}
    with RosbagsReader(folder) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            out.setdefault(conn.topic, [])
        for conn, t, raw in reader.messages():
            out[conn.topic].append((t, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def _float_bits(value) -> int:
    return int(np.float64(value).view(np.uint64))


def assert_columns_match(topic: str, ours: dict, messages: list[tuple[int, object]]) -> None:
    """Bag.columns' ``ours`` for ``topic`` against rosbags' ``messages``, every field and row."""
    if not messages:
        assert ours == {}, topic
        return
    rows = [flatten(m) for _t, m in messages]
    names = ["log_time"] + list(dict.fromkeys(k for row in rows for k in row))
    assert sorted(ours) == sorted(names), (topic, set(ours) ^ set(names))
    assert len(ours["log_time"]) == len(rows), topic
    assert [int(round(v * 1e9)) for v in ours["log_time"].tolist()] == [t for t, _ in messages]
    for name in names[1:]:
        column = ours[name]
        assert len(column) == len(rows), (topic, name)
        values = column.tolist()
        for i, row in enumerate(rows):
            got, want = values[i], row.get(name)
            where = (topic, name, i, got, want)
            if want is None:  # shorter than another message: NaN or ''
                assert got == "" if isinstance(got, str) else math.isnan(got), where
            elif isinstance(want, str):
                assert got == want, where
            elif isinstance(want, (float, np.floating)):
                assert isinstance(got, float), where
                assert _float_bits(got) == _float_bits(want), where
            elif isinstance(want, (bool, np.bool_)):  # (1.0 / 0.0 beside NaN padding)
                assert not (isinstance(got, float) and math.isnan(got)), where
                assert got == bool(want), where
            elif isinstance(got, float):  # integers beside NaN padding: a float column
                assert got == float(want), where
            else:
                assert got == int(want), where
