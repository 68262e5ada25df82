"""The direct engine without a recording: what the graph's nodes publish, kept as the values
they are made of instead of CDR bytes, and handed over as the columns of the bag the recorder
would have written (``ulpes_record.run_columns.RunColumns``): the same column names, dtypes and
values, the same topics and message counts. The run summary and the studies' analyses read
them as they read that bag; ``tests/test_direct_engine.py`` holds the two equal.

A step costs a few list appends (the models' outputs are new tuples every step, never changed
after: they are kept as they are); each column is made when it is first read. The few messages of
variable layout (/diagnostics, the cycle reports) are kept as their bytes and decoded by the bag
reader; the path markers and fixed frames are made and counted. /tf and the markers are counted,
not made: no column of theirs is read without a bag.
"""
from __future__ import annotations

from collections.abc import Mapping
from itertools import chain
from operator import attrgetter, itemgetter

import numpy as np

from ulpes_common import topics


def _time(ns: list[int]) -> np.ndarray:
    """Stamps in integer ns as the bag reader gives a Time: one rounding of ns / 1e9."""
    return np.array(ns, dtype=np.int64) / 1e9


def _constant(value: str, n: int):
    def build() -> np.ndarray:
        out = np.empty(n, dtype=object)
        out.fill(value)
        return out
    return build


def _stamped(ns: list[int]) -> dict:
    """The builders of a stamped topic's first columns (log time = header stamp)."""
    return {"log_time": lambda: _time(ns), "header.stamp": lambda: _time(ns),
            "header.frame_id": _constant("", len(ns))}


def _pair_builders(name: str, items: list, get, suffixes=("[0]", "[1]"), dtype=np.float64
                   ) -> dict:
    """The builders of ``name[0]`` and ``name[1]`` (or the other ``suffixes``) of ``get(item)``,
    a pair per item: both made in one pass when either is first read."""
    made: list[np.ndarray] = []

    def build(which: int) -> np.ndarray:
        if not made:
            flat = np.fromiter(chain.from_iterable(map(get, items)), dtype, 2 * len(items))
            made.extend((flat[0::2].copy(), flat[1::2].copy()))
        return made[which]

    return {name + suffixes[0]: lambda: build(0), name + suffixes[1]: lambda: build(1)}


def _floats(items: list, field: str) -> np.ndarray:
    return np.fromiter(map(attrgetter(field), items), np.float64, len(items))


class LazyColumns(Mapping):
    """A topic's columns (read-only arrays, in its bag's order), each made by its builder when
    first read, then kept."""

    def __init__(self, builders: dict):
        self._builders = builders
        self._made: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        column = self._made.get(name)
        if column is None:
            column = self._builders[name]()
            column.flags.writeable = False
            self._made[name] = column
        return column

    def __contains__(self, name) -> bool:
        return name in self._builders

    def __iter__(self):
        return iter(self._builders)

    def __len__(self) -> int:
        return len(self._builders)


class ColumnsOut:
    """A direct run's output (the methods of ``direct.Published``) kept as values; then
    :meth:`run_columns`. ``recorded``: {topic: type} the recorder would record, ``listed``: the
    topics it lists even when silent, ``publishers``: {topic: publishers} (their offered QoS)."""

    def __init__(self, graph, recorded: dict[str, str], listed: set[str],
                 publishers: dict[str, int]):
        from ulpes_bringup.direct import Published

        self._graph = graph
        self._recorded, self._listed, self._publishers = recorded, listed, publishers
        self._states: list = []        # (ns, measurement, applied motor, applied muscle)
        self._references: list = []    # (ns, AssistCommand)
        self._inner: list = []         # (ns, InnerLoopOutput)
        self._interactions: list = []  # (ns, StepRecord, accepted)
        self._payloads: dict[str, list] = {topics.DIAGNOSTICS: [], topics.CYCLE_REPORT: []}
        self._counted: dict[str, list[int]] = {}  # topic: log times (ns) of its messages
        self._latest_ns = 0  # the latest state's stamp: the recorder's /clock
        # The few messages made as bytes, by the nodes' own encoders (direct.Published).
        self._bytes = Published(self._sink, graph)

    def _sink(self, topic: str):
        """What ``Published`` hands a topic's bytes to: the payloads of /diagnostics and the
        cycle reports (logged at their header stamps), the count of the path markers and the
        fixed frames (logged at the latest /clock, as the recorder logs an unstamped message)."""
        from ulpes_record.bag_sink import header_stamp_ns

        if topic in self._payloads:
            kept = self._payloads[topic]
            return lambda data: kept.append((header_stamp_ns(data), data))
        if topic in (topics.PATH_MARKERS, topics.ROBOT_DESCRIPTION, topics.TF_STATIC):
            return lambda data: self._count(topic, self._latest_ns)
        return None

    def _count(self, topic: str, ns: int) -> None:
        self._counted.setdefault(topic, []).append(ns)

    # ----- what the nodes publish (direct.Published's methods) ------------------------------
    def start(self) -> None:
        self._bytes.start()

    def state(self, ns: int, m, motor, muscle) -> None:
        self._latest_ns = ns
        self._states.append((ns, m, motor, muscle))

    def reference(self, ns: int, a) -> None:
        self._references.append((ns, a))

    def cycle(self, ns: int, report) -> None:
        self._bytes.cycle(ns, report)

    def inner(self, ns: int, o) -> None:
        self._inner.append((ns, o))

    def interaction(self, ns: int, rec, accepted: bool) -> None:
        self._interactions.append((ns, rec, accepted))

    def frame(self, step: int, rec, ns: int, a) -> None:
        self._count(topics.TF, ns)
        self._count(topics.VISUALIZATION_MARKERS, ns)

    def status(self, node: str, ns: int, answered: int, undecodable: dict) -> None:
        self._bytes.status(node, ns, answered, undecodable)

    def plant_status(self, ns: int, level: int, values: dict) -> None:
        self._bytes.plant_status(ns, level, values)

    # ----- the columns ----------------------------------------------------------------------
    def _per_step_columns(self) -> dict[str, LazyColumns]:
        """Per per-step topic, its columns in its bag's order, each made when first read (a
        study reads the tracking error, funnels and torques, not every field: about half the
        work of making them all)."""
        T = topics
        out: dict[str, LazyColumns] = {}
        ns = [s[0] for s in self._states]
        out[T.CLOCK] = LazyColumns({"log_time": lambda: _time(ns), "clock": lambda: _time(ns)})
        m = [s[1] for s in self._states]
        # PlantMeasurement's position (i) and velocity (i + 1); the applied torque (effort)
        for topic, names, i, effort in ((T.EXO_JOINT_STATES, T.EXO_JOINT_NAMES, 2, 2),
                                        (T.PATIENT_JOINT_STATES, T.PATIENT_JOINT_NAMES, 4, 3)):
            cols = _stamped(ns)
            cols["name[0]"] = _constant(names[0], len(ns))
            cols["name[1]"] = _constant(names[1], len(ns))
            cols.update(_pair_builders("position", m, itemgetter(i)))
            cols.update(_pair_builders("velocity", m, itemgetter(i + 1)))
            cols.update(_pair_builders("effort", self._states, itemgetter(effort)))
            out[topic] = LazyColumns(cols)

        a = [r[1] for r in self._references]
        cols = _stamped([r[0] for r in self._references])
        cols["cycle"] = lambda: np.fromiter(map(attrgetter("cycle"), a), np.int64, len(a))
        cols["cycle_duration"] = lambda: _floats(a, "cycle_duration")
        cols["cycle_time"] = lambda: _floats(a, "cycle_time")
        cols.update(_pair_builders("endpoint_desired", a, attrgetter("endpoint_desired"),
                                   (".x", ".y")))
        cols["endpoint_desired.z"] = lambda: np.zeros(len(a))
        for field in ("position", "velocity", "acceleration", "assist_torque"):
            cols.update(_pair_builders(field, a, attrgetter(field)))
        out[T.ASSIST_REFERENCE] = LazyColumns(cols)

        ns_inner = [r[0] for r in self._inner]
        o = [r[1] for r in self._inner]
        command = _stamped(ns_inner)
        command.update(_pair_builders("effort", o, attrgetter("torque_saturated")))
        out[T.TORQUE_COMMAND] = LazyColumns(command)
        cols = _stamped(ns_inner)
        cols["law"] = lambda: np.array([x.law for x in o], dtype=object)
        for field in ("reference_position", "reference_velocity", "reference_acceleration",
                      "tracking_error", "funnel_lower", "funnel_upper"):
            cols.update(_pair_builders(field, o, attrgetter(field)))
        cols["shifting"] = lambda: _floats(o, "shifting")
        for field in ("auxiliary", "lumped_estimate", "adaptive_estimate", "torque_unsaturated",
                      "torque_saturated"):
            cols.update(_pair_builders(field, o, attrgetter(field)))
        cols.update(_pair_builders("funnel_violation", o, attrgetter("funnel_violation"),
                                   dtype=bool))
        out[T.INNER_STATE] = LazyColumns(cols)

        rec = [r[1] for r in self._interactions]
        cols = _stamped([r[0] for r in self._interactions])
        for field in ("assist_torque", "muscle_torque", "tremor_torque"):
            cols.update(_pair_builders(field, rec, attrgetter(field)))
        cols.update(_pair_builders("endpoint", rec, attrgetter("endpoint"), (".x", ".y")))
        cols["endpoint.z"] = lambda: np.zeros(len(rec))
        cols.update(_pair_builders("motor_torque", rec, attrgetter("motor_torque")))
        cols["movement_capability"] = lambda: _floats(rec, "movement_capability")
        accepted = [r[2] for r in self._interactions]
        cols["command_accepted"] = lambda: np.array(accepted, dtype=bool)
        out[T.INTERACTION] = LazyColumns(cols)
        return out

    def run_columns(self, run_info: dict, scenario_yaml: str | None, engine_info: dict):
        """The run as the columns of its bag (``ulpes_record.run_columns.RunColumns``), with
        the run metadata the recorder writes (``run_info``: ``recorder.run.info``) and the
        scenario ``scenario_yaml``; ``engine_info`` goes into the recording record."""
        from ulpes_bringup.direct import _qos, run_metadata
        from ulpes_record.bag_reader import TopicInfo
        from ulpes_record.bag_writer import message_definition
        from ulpes_record.run_columns import RunColumns

        recorder = self._graph.values.get("recorder") or {}
        recording: dict[str, str] = {"max_queue_backlog": "0", "real_time_factor": "",
                                     "clock_span": "[]", **engine_info}
        bag = RunColumns({"ulpes_sim.run": run_metadata(recorder, run_info),
                          "ulpes_sim.recording": recording}, scenario_yaml)
        per_step = self._per_step_columns()
        payloads = self._payloads
        stamps = self._stamps()
        received = 0
        for topic in sorted(self._recorded):
            type_name = self._recorded[topic]
            info = TopicInfo(topic, type_name, 0, _qos(self._publishers.get(topic, 0)),
                             message_definition(type_name))
            if topic in payloads:
                times = [t for t, _ in payloads[topic]]
            else:
                times = stamps.get(topic) or self._counted.get(topic, [])
            if not times and topic not in self._listed:
                continue  # never published: the recorder never registered it
            info.count = len(times)
            received += len(times)
            if topic in payloads:
                bag.add_payloads(info, times, [d for _, d in payloads[topic]])
            else:
                bag.add_topic(info, (min(times), max(times)) if times else None,
                              per_step.get(topic))
        recording["messages_received"] = str(received)
        return bag

    def _stamps(self) -> dict[str, list[int]]:
        """{per-step topic: its stamps in ns} (its log times: the recorder logs a stamped
        message at its stamp)."""
        T = topics
        states = [s[0] for s in self._states]
        inner = [r[0] for r in self._inner]
        return {T.CLOCK: states, T.EXO_JOINT_STATES: states, T.PATIENT_JOINT_STATES: states,
                T.ASSIST_REFERENCE: [r[0] for r in self._references],
                T.TORQUE_COMMAND: inner, T.INNER_STATE: inner,
                T.INTERACTION: [r[0] for r in self._interactions]}
