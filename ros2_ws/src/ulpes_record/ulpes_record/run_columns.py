"""A run's recording held in memory: the columns a :class:`~ulpes_record.bag_reader.Bag` gives,
made by whoever ran the graph instead of read back from a file (no ROS, no file).

The direct engine without ``--record`` (``ulpes_bringup.direct_columns``) collects what the
graph's nodes publish as values, not bytes, and hands them over as a :class:`RunColumns`; the
run summary (``metrics.compute_metrics``) and the studies' analyses read it exactly as they read
a bag: ``columns``, ``decoded_counts``, ``topics``, ``time_range_ns``, the run metadata and the
stored scenario's parameters. What needs the file itself (``messages``, ``raw_messages``,
attachments but the scenario, ``repair``) is not there: :class:`NotABagFile` says so.

Topics given as payloads (:meth:`RunColumns.add_payloads`: the few, variable-length messages of
a run, /diagnostics and the cycle reports) are decoded by the bag reader's own decoders; topics
given as columns are taken as they are (``tests/test_direct_engine.py`` holds them, name for
name, dtype for dtype and value for value, to the columns of the same run's bag).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from .bag_reader import (
    TopicInfo,
    columns_from_rows,
    flatten_message,
    lookup_parameter,
    parse_params_file,
    run_info_of,
)
from .cdr_columns import compile_flat_decoder, rows_to_columns


class NotABagFile(AttributeError):
    """Asked a :class:`RunColumns` for what only a bag file has."""


class RunColumns:
    """The columns of one run (see the module docstring). ``metadata``: the run metadata as the
    recorder stores it ({record name: {key: text}}, ``ulpes_sim.run`` and
    ``ulpes_sim.recording``); ``scenario_yaml``: the parameter file attached as the scenario."""

    truncated = False
    truncation_error = None
    folder = None

    def __init__(self, metadata: Mapping[str, Mapping[str, str]],
                 scenario_yaml: str | None = None):
        self._metadata = {name: dict(v) for name, v in metadata.items()}
        self.scenario_yaml = scenario_yaml
        self._params = parse_params_file(scenario_yaml) if scenario_yaml else {}
        self._topics: dict[str, TopicInfo] = {}
        self._columns: dict[str, dict[str, np.ndarray]] = {}
        self._spans: dict[str, tuple[int, int]] = {}

    # ----- filling it -----------------------------------------------------------------------
    def add_topic(self, info: TopicInfo, span_ns: tuple[int, int] | None,
                  columns: Mapping[str, np.ndarray] | None = None) -> None:
        """A topic of ``info.count`` messages logged from ``span_ns[0]`` to ``span_ns[1]``
        (None: no message) and, if it is read, its ``columns`` (``log_time`` in s first, as
        ``Bag.columns`` gives them; kept read-only): a dict of arrays, or a read-only Mapping
        that makes each when it is first read."""
        self._topics[info.name] = dataclasses.replace(info)
        if span_ns is not None and info.count:
            self._spans[info.name] = (int(span_ns[0]), int(span_ns[1]))
        if columns is not None and info.count:
            if isinstance(columns, dict):
                columns = dict(columns)
                for array in columns.values():
                    array.flags.writeable = False
            self._columns[info.name] = columns  # or a read-only Mapping that makes them

    def add_payloads(self, info: TopicInfo, log_times_ns: list[int], payloads: list[bytes]
                     ) -> None:
        """A topic given as its CDR payloads and log times (ns), decoded as the bag reader
        decodes a topic of variable layout."""
        info = dataclasses.replace(info, count=len(payloads))
        if not payloads:
            self.add_topic(info, None)
            return
        cols = {"log_time": np.array(log_times_ns, dtype=np.int64) / 1e9}
        decoder = compile_flat_decoder(info.type, info.definition)
        if decoder is not None:
            rows = [decoder.decode(data) for data in payloads]
            if any(row is None for row in rows):  # our own little-endian messages decode
                raise ValueError(f"{info.name}: a payload the flat decoder does not take")
            cols.update(rows_to_columns(decoder, rows))
        else:  # a type the flat decoders do not cover: mcap_ros2, as the bag reader does
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory

            decode = DecoderFactory().decoder_for("cdr", Schema(
                id=1, name=info.type, encoding="ros2msg", data=info.definition.encode()))
            cols.update(columns_from_rows([flatten_message(decode(d)) for d in payloads]))
        self.add_topic(info, (min(log_times_ns), max(log_times_ns)), cols)

    # ----- what a Bag answers ---------------------------------------------------------------
    def columns(self, topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
        """As ``Bag.columns``: per topic asked for, its columns (``{}``: absent or not held)."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = list(self._columns) if topics is None else list(dict.fromkeys(topics))
        out = {}
        for t in wanted:
            cols = self._columns.get(t, {})
            out[t] = dict(cols) if isinstance(cols, dict) else cols
        return out

    def decoded_counts(self, topics: Iterable[str] | None = None) -> dict[str, int]:
        return {name: info.count for name, info in self._topics.items()}

    @property
    def undecodable(self) -> dict[str, int]:
        return {}

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return {name: dataclasses.replace(info) for name, info in self._topics.items()}

    def time_range_ns(self, topic: str) -> tuple[int, int] | None:
        return self._spans.get(topic)

    @property
    def message_count(self) -> int:
        return sum(info.count for info in self._topics.values())

    @property
    def start_ns(self) -> int | None:
        return min((s[0] for s in self._spans.values()), default=None)

    @property
    def end_ns(self) -> int | None:
        return max((s[1] for s in self._spans.values()), default=None)

    @property
    def duration_s(self) -> float:
        start = self.start_ns
        return 0.0 if start is None else (self.end_ns - start) / 1e9

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        return {name: dict(v) for name, v in self._metadata.items()}

    @property
    def run_info(self) -> dict[str, Any]:
        return run_info_of(self._metadata)

    @property
    def recording_info(self) -> dict[str, str]:
        from .bag_reader import RECORDING_METADATA

        return dict(self._metadata.get(RECORDING_METADATA, {}))

    @property
    def scenario_parameters(self) -> dict[str, dict[str, Any]]:
        return {node: dict(params) for node, params in self._params.items()}

    def parameter(self, node: str, name: str, default: Any = None) -> Any:
        return lookup_parameter(self._params, node, name, default)

    @property
    def scenario_name(self) -> str:
        return str(self.run_info.get("scenario_name") or self.run_info.get("scenario") or "")

    def __getattr__(self, name: str):
        if name in ("messages", "raw_messages", "events", "attachments", "to_pandas",
                    "mcap_path", "path", "summary", "header", "metadata_yaml"):
            raise NotABagFile(f"RunColumns.{name}: a run held in memory has no bag file (run "
                              "with --record to keep one)")
        raise AttributeError(name)
