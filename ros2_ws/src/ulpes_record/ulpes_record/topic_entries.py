"""The recorder's and the live view's topic lists: ``/name:pkg/msg/Type`` entries and the classes
of their types (shared by ``recorder_node`` and ``live_node``, which used to import each other).
"""
from __future__ import annotations

import importlib

from ulpes_common import topics as graph

from .bag_writer import full_type_name

#: ``/topic:pkg/msg/Type`` of every topic of the graph's table (ulpes_common.topics.PUBLISHED,
#: display topics included) and /rosout: subscribed before anything publishes.
DEFAULT_TOPICS = tuple(f"{name}:{type_name}" for name, type_name in graph.GRAPH_TOPICS.items())


def parse_topic_entry(entry: str) -> tuple[str, str | None]:
    """``'/a/b:pkg/msg/T'`` -> (``'/a/b'``, ``'pkg/msg/T'``); ``'/a/b'`` -> (``'/a/b'``, None)."""
    name, _, type_name = entry.strip().partition(":")
    if not name.startswith("/"):
        raise ValueError(f"topic {name!r} must be an absolute name")
    return name, (full_type_name(type_name.strip()) if type_name.strip() else None)


def message_class(type_name: str):
    """The generated Python class of ``pkg/msg/Type`` (no rosidl_runtime_py in the wheels)."""
    pkg, ns, name = full_type_name(type_name).split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
