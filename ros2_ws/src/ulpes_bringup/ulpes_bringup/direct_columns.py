"""The direct engine without a recording: what the graph's nodes publish, kept as the values
they are made of instead of CDR bytes, and handed over as the columns of the bag the recorder
would have written (``ulpes_record.run_columns.RunColumns``): the same column names, dtypes and
values, the same topics and message counts. The run summary and the studies' analyses read
them as they read that bag; ``tests/test_direct_engine.py`` holds the two equal.

A step costs a few list appends (the models' outputs are new tuples every step, never changed
after: they are kept as they are); the columns are built once, at the end. The few messages of
variable layout (/diagnostics, the cycle reports) are kept as their bytes and decoded by the bag
reader. The visual topics are counted, not made: no column of theirs is read without a bag.
"""
from __future__ import annotations

from itertools import chain
from operator import attrgetter

import numpy as np

from ulpes_common import cdr_messages, topics


def _time(ns: list[int]) -> np.ndarray:
    """Stamps in integer ns as the bag reader gives a Time: one rounding of ns / 1e9."""
    return np.array(ns, dtype=np.int64) / 1e9


def _text(value: str, n: int) -> np.ndarray:
    out = np.empty(n, dtype=object)
    out.fill(value)
    return out


def _pair_columns(rows, fields: tuple[str, ...], n: int) -> dict[str, np.ndarray]:
    """``{field[0]: ..., field[1]: ...}`` of ``n`` rows, each a tuple of one pair per field:
    one pass over all of them (a 40 s run has 40 001 rows a topic)."""
    flat = np.fromiter(chain.from_iterable(chain.from_iterable(rows)), np.float64,
                       2 * len(fields) * n).reshape(n, len(fields), 2)
    out = {}
    for k, field in enumerate(fields):
        out[f"{field}[0]"], out[f"{field}[1]"] = flat[:, k, 0].copy(), flat[:, k, 1].copy()
    return out


#: The pair fields of the models' outputs, in the order of their messages' columns.
_REFERENCE_PAIRS = ("endpoint_desired", "position", "velocity", "acceleration", "assist_torque")
_INNER_PAIRS = ("reference_position", "reference_velocity", "reference_acceleration",
                "tracking_error", "funnel_lower", "funnel_upper", "auxiliary", "lumped_estimate",
                "adaptive_estimate", "torque_unsaturated", "torque_saturated")
_INTERACTION_PAIRS = ("assist_torque", "muscle_torque", "tremor_torque", "endpoint",
                      "motor_torque")


def _floats(items: list, field: str) -> np.ndarray:
    return np.fromiter(map(attrgetter(field), items), np.float64, len(items))


def _stamped(ns: list[int]) -> dict:
    t = _time(ns)
    return {"log_time": t, "header.stamp": t.copy(), "header.frame_id": _text("", len(ns))}


class ColumnsOut:
    """A direct run's output (the methods of ``direct.Published``) kept as values; then
    :meth:`run_columns`. ``recorded``: {topic: type} the recorder would record, ``listed``: the
    topics it lists even when silent, ``publishers``: {topic: publishers} (their offered QoS)."""

    def __init__(self, graph, recorded: dict[str, str], listed: set[str],
                 publishers: dict[str, int]):
        self._graph = graph
        self._recorded, self._listed, self._publishers = recorded, listed, publishers
        self._states: list = []        # (ns, measurement, applied motor, applied muscle)
        self._references: list = []    # (ns, AssistCommand)
        self._inner: list = []         # (ns, InnerLoopOutput)
        self._interactions: list = []  # (ns, StepRecord, accepted)
        self._diagnostics: list = []   # (ns, DiagnosticArray bytes)
        self._cycles: list = []        # (ns, CycleReport bytes)
        self._counted: dict[str, list[int]] = {}  # topic: log times (ns) of its messages

    def _count(self, topic: str, ns: int) -> None:
        self._counted.setdefault(topic, []).append(ns)

    # ----- what the nodes publish (direct.Published's methods) ------------------------------
    def start(self) -> None:
        self._count(topics.PATH_MARKERS, 0)
        if self._graph.frames.every is not None:
            self._count(topics.ROBOT_DESCRIPTION, 0)
            self._count(topics.TF_STATIC, 0)

    def state(self, ns: int, m, motor, muscle) -> None:
        self._states.append((ns, m, motor, muscle))

    def reference(self, ns: int, a) -> None:
        self._references.append((ns, a))

    def cycle(self, ns: int, report) -> None:
        self._cycles.append((ns, cdr_messages.encode_cycle_report(
            ns, report.cycle, float(report.start_time), float(report.duration),
            float(report.mean_assist), report.mean_assist_definition,
            float(report.next_duration))))
        self._count(topics.PATH_MARKERS, ns)

    def inner(self, ns: int, o) -> None:
        self._inner.append((ns, o))

    def interaction(self, ns: int, rec, accepted: bool) -> None:
        self._interactions.append((ns, rec, accepted))

    def frame(self, step: int, rec, ns: int, a) -> None:
        self._count(topics.TF, ns)
        self._count(topics.VISUALIZATION_MARKERS, ns)

    def status(self, node: str, ns: int, answered: int, undecodable: dict) -> None:
        from ulpes_bringup.direct import _OK, encode_diagnostic_array

        self._diagnostics.append((ns, encode_diagnostic_array(ns, [(
            _OK, f"ulpes_control: {node}", "lock-step", "",
            {"answered_steps": answered, **undecodable})])))

    def plant_status(self, ns: int, level: int, values: dict) -> None:
        from ulpes_bringup.direct import encode_diagnostic_array

        self._diagnostics.append((ns, encode_diagnostic_array(ns, [(
            level, "ulpes_sim: plant", "lock-step", "pybullet", values)])))

    # ----- the columns ----------------------------------------------------------------------
    def _per_step_columns(self) -> dict[str, dict]:
        T = topics
        out: dict[str, dict] = {}
        ns = [s[0] for s in self._states]
        out[T.CLOCK] = {"log_time": _time(ns), "clock": _time(ns)}
        for topic, names, which in ((T.EXO_JOINT_STATES, T.EXO_JOINT_NAMES, "exo"),
                                    (T.PATIENT_JOINT_STATES, T.PATIENT_JOINT_NAMES, "patient")):
            i = 2 if which == "exo" else 4  # PlantMeasurement's position, then velocity
            effort = 2 if which == "exo" else 3  # applied motor or muscle torque
            pairs = _pair_columns(((s[1][i], s[1][i + 1], s[effort]) for s in self._states),
                                  ("position", "velocity", "effort"), len(ns))
            cols = _stamped(ns)
            cols["name[0]"], cols["name[1]"] = _text(names[0], len(ns)), _text(names[1], len(ns))
            cols.update(pairs)
            out[topic] = cols

        ns = [r[0] for r in self._references]
        a = [r[1] for r in self._references]
        cols = _stamped(ns)
        cols["cycle"] = np.fromiter(map(attrgetter("cycle"), a), np.int64, len(a))
        cols["cycle_duration"] = _floats(a, "cycle_duration")
        cols["cycle_time"] = _floats(a, "cycle_time")
        pairs = _pair_columns(map(attrgetter(*_REFERENCE_PAIRS), a), _REFERENCE_PAIRS, len(a))
        cols["endpoint_desired.x"] = pairs.pop("endpoint_desired[0]")
        cols["endpoint_desired.y"] = pairs.pop("endpoint_desired[1]")
        cols["endpoint_desired.z"] = np.zeros(len(a))
        cols.update(pairs)
        out[T.ASSIST_REFERENCE] = cols

        ns = [r[0] for r in self._inner]
        o = [r[1] for r in self._inner]
        pairs = _pair_columns(map(attrgetter(*_INNER_PAIRS), o), _INNER_PAIRS, len(o))
        command = _stamped(ns)
        command["effort[0]"] = pairs["torque_saturated[0]"].copy()
        command["effort[1]"] = pairs["torque_saturated[1]"].copy()
        out[T.TORQUE_COMMAND] = command
        cols = _stamped(ns)
        cols["law"] = np.array([x.law for x in o], dtype=object)
        for name in _INNER_PAIRS[:6]:
            cols[f"{name}[0]"], cols[f"{name}[1]"] = pairs[f"{name}[0]"], pairs[f"{name}[1]"]
        cols["shifting"] = _floats(o, "shifting")
        cols.update((k, v) for k, v in pairs.items() if k not in cols)
        violation = np.fromiter(chain.from_iterable(map(attrgetter("funnel_violation"), o)),
                                bool, 2 * len(o))
        cols["funnel_violation[0]"] = violation[0::2].copy()
        cols["funnel_violation[1]"] = violation[1::2].copy()
        out[T.INNER_STATE] = cols

        ns = [r[0] for r in self._interactions]
        rec = [r[1] for r in self._interactions]
        pairs = _pair_columns(map(attrgetter(*_INTERACTION_PAIRS), rec), _INTERACTION_PAIRS,
                              len(rec))
        cols = _stamped(ns)
        for name in _INTERACTION_PAIRS[:3]:
            cols[f"{name}[0]"], cols[f"{name}[1]"] = pairs[f"{name}[0]"], pairs[f"{name}[1]"]
        cols["endpoint.x"], cols["endpoint.y"] = pairs["endpoint[0]"], pairs["endpoint[1]"]
        cols["endpoint.z"] = np.zeros(len(rec))
        cols["motor_torque[0]"], cols["motor_torque[1]"] = (pairs["motor_torque[0]"],
                                                            pairs["motor_torque[1]"])
        cols["movement_capability"] = _floats(rec, "movement_capability")
        cols["command_accepted"] = np.fromiter((r[2] for r in self._interactions), bool, len(rec))
        out[T.INTERACTION] = cols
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
        payloads = {topics.DIAGNOSTICS: self._diagnostics, topics.CYCLE_REPORT: self._cycles}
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
