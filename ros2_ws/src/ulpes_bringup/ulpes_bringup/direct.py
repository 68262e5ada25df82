"""The direct engine: the graph's plant, outer loop and inner loop stepped in lock-step in one
process with no middleware, publishing what the graph's nodes publish (no rclpy).

    python3 -m ulpes_bringup.direct [run_sim's options]   # a run folder as run_sim writes it

It runs the model objects the nodes wrap (``ulpes_sim.plant_model.Plant``,
``ulpes_control.outer_loop.OuterLoopController``, ``ulpes_control.inner_loop.
InnerLoopController``) with the effective parameters run_sim gives the nodes (its own
``build_scenario`` and ``apply_run_settings``: scenario, overlays, ``--set``, every node's
declared ParamSpecs and checks), and feeds each model what its node reads: the values
``ulpes_common.wire`` would read from the CDR bytes ``ulpes_common.cdr_messages`` builds (the
same floats: a float64 crosses CDR unchanged, so no bytes are made or read between the models),
in the order of the one-process graph (step k: the plant's state, the outer loop's answer with the
Interaction of step k − 1, the inner loop's, then the plant applies the command of step
k − ``command.delay_steps`` and integrates). The run ends as the plant ends it: the duration
reached (the final state published and answered) or the physics diverged.

Without a recording (``--no-record``; a study's runs unless ``--record``) nothing is encoded:
``direct_columns`` keeps the outputs and hands the run over as the columns its bag would give
(``ulpes_record.run_columns.RunColumns``), which the metrics and a study's analysis read.

What it publishes, and records as the recorder does (its sink, ``bag.writer``: a child process,
``ulpes_record.bag_process``, or a thread, ``bag_sink``, into a ``BagWriter``; its log-time
rules, run metadata and scenario attachment): the same bytes and stamps as the graph on every
per-step topic, /ulpes/outer/cycle and the path markers at each cycle end, /robot_description,
/tf_static, /tf and the markers (``ulpes_sim.visual.VisualFrames``), and /diagnostics: the
plant's status every ``diagnostics.period`` and at the end, the controllers' at every whole
simulated second, with the same keys and values except the plant's wall-clock counters
(``stalls``, ``longest_wait``, ``recorder_holds``, ``longest_recorder_hold``: always 0 here; the
graph's depend on the load).
Not published: /rosout (no logs), /parameter_events, the recorder's ready and progress topics.
``tests/test_direct_engine.py`` holds it to the graph, topic by topic and stamp by stamp (the
bag of a per-node graph holds the payloads as DDS delivers them between processes: padded with
zeros to a multiple of 4 bytes; the one-process graph's recorder takes them as published).

Refused (:func:`refusal`), because equality cannot hold: real-time mode (the graph's steps then
depend on the wall clock), a graph without all three nodes (a node started by hand, a user's
own controller, ``--nodes``), the live view, a run without an end (duration 0).
"""
from __future__ import annotations

import contextlib
import datetime
import gc
import json
import math
import sys
import time
from pathlib import Path

from ulpes_common import cdr_messages, topics, wire
from ulpes_common.cdr import CdrWriter
from ulpes_common.lockstep import STATUS_PERIOD_NS, CommandDelay
from ulpes_common.markers import LINE_STRIP, MarkerSpec, encode_marker_array

#: The nodes a direct run stands for: all of the graph's, nothing started elsewhere.
GRAPH_NODES = ("plant", "outer_loop", "inner_loop")
#: The plant's /diagnostics counters that measure wall time (0 here; the graph's vary with load).
WALL_CLOCK_COUNTERS = ("stalls", "longest_wait", "recorder_holds", "longest_recorder_hold")
#: Returned by :func:`main` (instead of an exit status) when ``deadline`` passed.
TIMED_OUT = "timeout"
_DEADLINE_CHECK = 1000  # steps between two looks at the wall clock for ``deadline``
_OK, _WARN = 0, 1       # diagnostic_msgs/DiagnosticStatus levels


class Refused(ValueError):
    """A run the direct engine cannot make equal to the graph's; the message says why."""


def refusal(values: dict, nodes=GRAPH_NODES, live: bool = False) -> str | None:
    """Why the direct engine cannot stand for the graph of ``values`` (effective parameters,
    {node: {name: value}}), or None. ``nodes``: the graph's nodes of the run (a node left out is
    started elsewhere: by hand, or a user's own controller); ``live``: a live view."""
    missing = [n for n in GRAPH_NODES if n not in set(nodes)]
    if missing:
        return (f"the run leaves out {', '.join(missing)} (a node started by hand or a user's own "
                "controller answers it): its steps wait on that process, which the direct "
                "engine does not run")
    for node in GRAPH_NODES:
        if (values.get(node) or {}).get("mode", "lockstep") == "realtime":
            return (f"{node}.mode is realtime: the graph then steps on the wall clock with the "
                    "newest command, so its results depend on the machine's timing")
    if not float((values.get("plant") or {}).get("duration", 40.0)) > 0:
        return "plant.duration is 0: the graph runs until it is stopped"
    if live:
        return "the live view streams the running graph"
    return None


def _pick(values: dict, specs) -> dict:
    """A node's model parameters (its ParamSpecs), without the node's plumbing."""
    names = {s.name for s in specs}
    return {k: v for k, v in values.items() if k in names}


def _qos(publishers: int) -> list[dict]:
    """What the recorder stores as a graph topic's offered QoS: one profile per publisher, as
    rmw reports a table publisher (reliable, transient-local; history and depth unknown)."""
    from ulpes_record.bag_writer import qos_profile_dict

    return [qos_profile_dict(history="unknown", depth=0, durability="transient_local")
            for _ in range(publishers)]


def encode_string(data: str) -> bytes:
    """std_msgs/msg/String."""
    w = CdrWriter()
    w.string(data)
    return w.bytes()


def encode_diagnostic_array(stamp_ns: int, statuses) -> bytes:
    """diagnostic_msgs/msg/DiagnosticArray: ``statuses`` = [(level, name, message, hardware_id,
    {key: value})], values written as ``str(value)`` (what the nodes publish)."""
    w = CdrWriter()
    w.time(*divmod(stamp_ns, 1_000_000_000))
    w.string("")
    w.u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        w.u8(level)
        w.string(name)
        w.string(message)
        w.string(hardware_id)
        w.u32(len(values))
        for key, value in values.items():
            w.string(key)
            w.string(str(value))
    return w.bytes()


def recorded_topics(recorder: dict, publishers: dict[str, int]
                    ) -> tuple[dict[str, str], set[str]]:
    """What the recorder of parameters ``recorder`` records of a graph whose topics have
    ``publishers``: ({topic: type}, the topics listed even when silent). Its record.topics
    (typed ones listed even when silent) and, with discovery on, every graph topic that has a
    publisher."""
    from ulpes_record.topic_entries import DEFAULT_TOPICS, parse_topic_entry

    wanted = [parse_topic_entry(e) for e in recorder.get("record.topics", DEFAULT_TOPICS)]
    types = {name: t for name, t in wanted if t}
    listed = set(types)
    untyped = {name for name, t in wanted if not t}
    discover = float(recorder.get("record.discovery_period", 0.5)) > 0
    for name, type_name in topics.GRAPH_TOPICS.items():
        if publishers.get(name) and (discover or name in untyped):
            types.setdefault(name, type_name)
    return types, listed


def run_metadata(recorder: dict, run_info: dict) -> dict[str, str]:
    """The run metadata record (``ulpes_sim.run``) as the recorder writes it."""
    from ulpes_record import __version__

    info = {"recorder": f"ulpes_record {__version__}",
            "scenario_name": recorder.get("run.scenario_name", ""),
            "scenario_file": recorder.get("run.scenario_file", ""),
            "started_at": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
    for key, value in run_info.items():
        info[str(key)] = value if isinstance(value, str) else json.dumps(value)
    info["run_info"] = json.dumps(run_info)
    return info


class _Recording:
    """The recorder's part: topics registered on their first message with their offered QoS,
    bytes queued to the recorder's sink (``bag.writer``: ``process``, a
    :class:`~ulpes_record.bag_process.ProcessBagSink`, or ``thread``, a
    :class:`~ulpes_record.bag_sink.BagSink`; either writes the bag with the recorder's log-time
    rules), run metadata and the scenario attachment as the recorder stores them; the topics
    that stayed silent listed with 0 messages at the end."""

    def __init__(self, folder: Path, recorder: dict, publishers: dict[str, int],
                 scenario_text: bytes | None, run_info: dict):
        from ulpes_record.bag_process import ProcessBagSink
        from ulpes_record.bag_sink import BagSink
        from ulpes_record.bag_writer import BagWriter

        options = dict(chunk_size=recorder.get("bag.chunk_size", 1 << 20),
                       compression=recorder.get("bag.compression", "zstd"))
        if recorder.get("bag.writer", "process") == "process":  # the recorder's choice
            self.sink = self._bag = ProcessBagSink(folder, **options)
        else:
            self._bag = BagWriter(folder, **options)
            self.sink = BagSink(self._bag)
        self._types, self._listed = recorded_topics(recorder, publishers)
        self._publishers = publishers
        self._keys: dict[str, int] = {}
        self.received = 0
        info = run_metadata(recorder, run_info)
        self._bag.add_metadata("ulpes_sim.run", info)
        self._bag.set_custom_data({k: info[k] for k in ("scenario_name", "law", "seed")
                                   if k in info})
        if scenario_text is not None:
            self._bag.add_attachment("scenario.yaml", scenario_text, "application/yaml",
                                     create_time_ns=time.time_ns())
        self.sink.start()

    def put_for(self, topic: str):
        """The callable that records one payload of ``topic`` (None: not recorded)."""
        if topic not in self._types:
            return None
        put = self.sink.put_clock if topic == topics.CLOCK else self.sink.put
        keys = self._keys

        def record(data: bytes) -> None:
            key = keys.get(topic)
            if key is None:
                key = keys[topic] = self._register(topic)
            self.received += 1
            put((key, data))

        return record

    def _register(self, topic: str) -> int:
        from ulpes_record.bag_writer import message_definition

        type_name = self._types[topic]
        return self.sink.register(topic, type_name, message_definition(type_name),
                                  _qos(self._publishers.get(topic, 0)),
                                  gated=topic in topics.GATED_TOPICS)

    def close(self, engine_info: dict) -> dict[str, int]:
        for topic in sorted(self._listed):
            if topic not in self._keys:  # subscribed but silent: listed with 0
                self._keys[topic] = self._register(topic)
        rtf = self.sink.real_time_factor()
        final = {"ulpes_sim.recording": {
            "messages_received": self.received, "max_queue_backlog": self.sink.max_backlog,
            "real_time_factor": "" if rtf is None else f"{rtf:.6g}",
            "clock_span": json.dumps(self.sink.clock_span),
            "finished_at": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            **engine_info}}
        return self.sink.close(final)


class Outcome:
    """How a direct run ended: ``code`` (ulpes_common.outcome: 0 ok, 3 diverged, 1 failed),
    ``node`` and ``reason`` (what the node would report), ``steps`` the plant took of ``dt``
    each, ``wall_s`` of the stepping; ``interrupted`` (Ctrl-C), ``timed_out`` (the deadline)."""

    def __init__(self, code: int = 0, node: str = "", reason: str = "duration reached"):
        self.code, self.node, self.reason = code, node, reason
        self.failure: tuple[str, str] | None = None  # (node, reason): it did not start
        self.steps = 0
        self.dt = 0.0
        self.wall_s = 0.0
        self.interrupted = False
        self.timed_out = False


class DirectGraph:
    """One run of the three nodes' models (see the module docstring). ``values``: the effective
    parameters ({node: {name: value}}, what run_sim writes to params.yaml)."""

    def __init__(self, values: dict):
        why = refusal(values)
        if why:
            raise Refused(f"the direct engine cannot stand for this graph: {why}")
        self.values = values
        self.plant = self.outer = self.inner = None
        self.failure: tuple[str, str] | None = None  # (node, reason): a node that did not start
        try:
            self._build()
        except ValueError as exc:  # ParameterError, also of a model's cross-checks
            self.close()
            self.failure = (self._building, f"parameter error: {exc}")

    def _build(self) -> None:
        from ulpes_control.inner_loop import (
            LAW_MODULES_SPEC,
            InnerLoopController,
            inner_loop_params,
        )
        from ulpes_control.laws import load_laws
        from ulpes_control.outer_loop import OUTER_LOOP_PARAMS, OuterLoopController
        from ulpes_control.trajectory import path_polyline
        from ulpes_sim.plant_model import PLANT_PARAMS, Plant
        from ulpes_sim.visual import VisualFrames

        v = self.values
        plant, outer, inner = (dict(v.get(n) or {}) for n in ("plant", "outer_loop",
                                                               "inner_loop"))
        # The one-process host's order: outer loop, inner loop, plant.
        self._building = "outer_loop"
        self.outer = OuterLoopController(_pick(outer, OUTER_LOOP_PARAMS))
        self.path_marker = MarkerSpec("desired_path", 0, LINE_STRIP, (0.004, 0.0, 0.0),
                                       (0.1, 0.75, 0.2, 0.8))
        self.path_marker.points = [(x, y, 0.0) for x, y in
                                    path_polyline(self.outer.generator.path)]
        self._building = "inner_loop"
        load_laws(inner.get(LAW_MODULES_SPEC.name) or ())
        self.inner = InnerLoopController(_pick(inner, inner_loop_params()))
        self._building = "plant"
        self.plant = Plant(_pick(plant, PLANT_PARAMS), seed=int(plant.get("seed", 0)),
                           gui=bool(plant.get("gui", False)))
        self.frames = VisualFrames(self.plant, float(plant.get("visualization.rate", 50.0)),
                                   float(plant.get("visualization.trail_duration", 2.0)))
        dt = self.plant.dt
        self.end_step = int(round(float(plant["duration"]) / dt))
        self.diag_every = max(1, int(round(float(plant.get("diagnostics.period", 1.0)) / dt)))
        self.delay_steps = int(plant.get("command.delay_steps", 0))
        self.reject_above = float(plant.get("command.reject_above", 1e6))

    def publishers(self) -> dict[str, int]:
        """{topic: its publishers in this run} (the recorder's offered QoS, one per publisher)."""
        visual = self.frames.every is not None
        out = {}
        for t in topics.published_topics(GRAPH_NODES, visualization=visual):
            out[t.name] = sum(n in GRAPH_NODES for n in (t.publisher, *t.also_published_by))
        return out

    def close(self) -> None:
        if self.plant is not None:
            self.plant.close()

    # ----- the run ----------------------------------------------------------------------------
    def run(self, out=None, deadline: float | None = None) -> Outcome:
        """Step to the end, handing what each node publishes to ``out``: a :class:`Published`
        (the CDR bytes, to a recording) or a ``direct_columns.ColumnsOut`` (the values, no
        bytes); default: published to nothing. ``deadline``: a ``time.monotonic()`` after which
        the run stops (``Outcome.timed_out``); KeyboardInterrupt stops it too
        (``Outcome.interrupted``).

        Each model is fed the values its node reads from the bytes: the same floats (a float64
        goes through CDR unchanged, and every per-joint field is a tuple of Python floats on
        both sides), so no bytes are made or read between the models; ``tests/
        test_direct_engine.py`` holds the result to the graph's."""
        from ulpes_sim.plant_model import InvalidCommand, PlantDiverged

        out = out if out is not None else Published(lambda topic: None, self)
        plant, outer, inner, frames = self.plant, self.outer, self.inner, self.frames
        publish_state, publish_reference, publish_cycle = out.state, out.reference, out.cycle
        publish_inner, publish_interaction = out.inner, out.interaction
        publish_frame, publish_status, publish_plant = out.frame, out.status, out.plant_status
        measure, apply_and_step = plant.measure, plant.apply_and_step
        record_interaction, outer_update, inner_update = (outer.record_interaction,
                                                          outer.update, inner.update)
        delay = CommandDelay(self.delay_steps)
        reject_above, diag_every, end_step = self.reject_above, self.diag_every, self.end_step
        every = frames.every
        dt_ns = int(round(plant.dt * 1e9))
        isfinite = math.isfinite
        undecodable = wire.DropCounts().diagnostic_values()  # the nodes' keys: all 0 here
        # The lock-step plant's counters, in its order (its /diagnostics keys).
        counters = {"steps": 0, "deadline_misses": 0, "rejected_commands": 0, "stalls": 0,
                    "longest_wait": 0.0, "recorder_holds": 0, "longest_recorder_hold": 0.0}
        answered = {"outer_loop": 0, "inner_loop": 0}

        def plant_diagnostics(step: int) -> None:
            c = counters
            values = dict(c)
            values.update(undecodable)
            sat = plant.saturation_counts
            values["saturation_shoulder"], values["saturation_elbow"] = int(sat[0]), int(sat[1])
            values["sim_time"] = f"{step * plant.dt:.3f}"
            level = _OK if c["deadline_misses"] + c["rejected_commands"] == 0 else _WARN
            publish_plant(step * dt_ns, level, values)

        def state(step: int):
            ns = step * dt_ns
            m = measure()
            publish_state(ns, m, applied_motor, applied_muscle)
            return ns, m

        def answer(ns: int, m):
            """The outer loop, then the inner loop, on the state ``m`` stamped ``ns``: (the
            outer loop's AssistCommand, the command's torques) as the plant reads them."""
            if interaction is not None:  # the Interaction of the step it answered before
                record_interaction(interaction.assist_torque, interaction.muscle_torque)
            a = outer_update(ns * 1e-9, m.patient_position, m.patient_velocity)
            publish_reference(ns, a)
            if a.cycle_report is not None:
                publish_cycle(ns, a.cycle_report)
            answered["outer_loop"] += 1
            if ns % STATUS_PERIOD_NS == 0:
                publish_status("outer_loop", ns, answered["outer_loop"], undecodable)
            o = inner_update(ns * 1e-9, m.exo_position, m.exo_velocity, applied_motor,
                             m.patient_position, m.patient_velocity, a.assist_torque)
            publish_inner(ns, o)
            answered["inner_loop"] += 1
            if ns % STATUS_PERIOD_NS == 0:
                publish_status("inner_loop", ns, answered["inner_loop"], undecodable)
            return a, o.torque_saturated

        out.start()
        outcome = Outcome()
        applied_motor = applied_muscle = (0.0, 0.0)
        interaction = None
        step = 0
        t0 = time.monotonic()
        ns, m = state(0)
        try:
            while True:
                a, effort = answer(ns, m)
                if len(effort) != 2 or not all(isfinite(e) and abs(e) <= reject_above
                                               for e in effort):
                    counters["rejected_commands"] += 1
                    command = None
                else:
                    command = (float(effort[0]), float(effort[1]))
                # The plant's _advance: the command of step k − d, the pending reference.
                command = delay.push(command)
                try:
                    try:
                        rec = apply_and_step(command, a.position, a.velocity)
                    except InvalidCommand:
                        counters["rejected_commands"] += 1
                        rec = apply_and_step(None, a.position, a.velocity)
                        command = None
                except PlantDiverged as exc:
                    t = step * plant.dt
                    outcome.code, outcome.node = 3, "plant"
                    outcome.reason = f"plant diverged at t = {t:.3f} s sim: {exc}"
                    state(step)  # the final state: the one before, again
                    plant_diagnostics(step)
                    break
                publish_interaction(ns, rec, command is not None)
                interaction = rec
                applied_motor, applied_muscle = rec.motor_torque, rec.muscle_torque
                step += 1
                counters["steps"] = step
                if step % diag_every == 0:
                    plant_diagnostics(step)
                if step >= end_step:  # the final state, answered by the controllers
                    ns, m = state(step)
                    plant_diagnostics(step)
                    answer(ns, m)
                    break
                ns, m = state(step)
                if every is not None and step % every == 0:
                    publish_frame(step, rec, ns, a)
                if deadline is not None and step % _DEADLINE_CHECK == 0 \
                        and time.monotonic() > deadline:
                    outcome.timed_out = True
                    break
        except KeyboardInterrupt:
            outcome.interrupted = True
        outcome.steps = step
        outcome.wall_s = time.monotonic() - t0
        return outcome


class Published:
    """What the nodes publish, as the CDR bytes they publish, to ``sink(topic)``: the callable
    taking each payload of ``topic`` (None: not recorded)."""

    def __init__(self, sink, graph: DirectGraph):
        T = topics
        put = {name: sink(name) or _drop for name in T.GRAPH_TOPICS}
        self._put = put
        self._graph = graph
        self._clock, self._exo, self._patient = (put[T.CLOCK], put[T.EXO_JOINT_STATES],
                                                 put[T.PATIENT_JOINT_STATES])
        self._reference, self._cycle, self._path = (put[T.ASSIST_REFERENCE],
                                                    put[T.CYCLE_REPORT], put[T.PATH_MARKERS])
        self._command, self._inner, self._interaction = (put[T.TORQUE_COMMAND],
                                                         put[T.INNER_STATE], put[T.INTERACTION])
        self._diag, self._tf, self._markers = (put[T.DIAGNOSTICS], put[T.TF],
                                               put[T.VISUALIZATION_MARKERS])
        self._encode_clock = cdr_messages.encode_clock
        self._encode_exo = cdr_messages.JointStateEncoder(T.EXO_JOINT_NAMES).encode
        self._encode_patient = cdr_messages.JointStateEncoder(T.PATIENT_JOINT_NAMES).encode
        self._encode_interaction = cdr_messages.InteractionEncoder().encode
        self._encode_reference = cdr_messages.AssistReferenceEncoder().encode
        self._encode_command = cdr_messages.JointTorqueCommandEncoder().encode

    def start(self) -> None:
        """At construction: the outer loop's path, the plant's description and fixed frames."""
        g = self._graph
        self._path(encode_marker_array([g.path_marker], 0))
        frames = g.frames
        if frames.every is not None:
            self._put[topics.ROBOT_DESCRIPTION](encode_string(frames.description()))
            self._put[topics.TF_STATIC](cdr_messages.TFMessageEncoder(
                [(t.parent, t.child) for t in frames.static_frames()]).encode(
                0, [(t.translation, t.rotation) for t in frames.static_frames()]))

    def state(self, ns: int, m, motor, muscle) -> None:
        self._clock(self._encode_clock(ns))
        self._exo(self._encode_exo(ns, m.exo_position, m.exo_velocity, motor))
        self._patient(self._encode_patient(ns, m.patient_position, m.patient_velocity, muscle))

    def reference(self, ns: int, a) -> None:
        d = a.endpoint_desired
        self._reference(self._encode_reference(
            ns, a.cycle, a.cycle_duration, a.cycle_time, (float(d[0]), float(d[1]), 0.0),
            a.position, a.velocity, a.acceleration, a.assist_torque))

    def cycle(self, ns: int, report) -> None:
        self._cycle(cdr_messages.encode_cycle_report(
            ns, report.cycle, float(report.start_time), float(report.duration),
            float(report.mean_assist), report.mean_assist_definition,
            float(report.next_duration)))
        self._path(encode_marker_array([self._graph.path_marker], ns))

    def inner(self, ns: int, o) -> None:
        self._command(self._encode_command(ns, o.torque_saturated))
        self._inner(cdr_messages.encode_inner_loop_state(
            ns, o.law, o.reference_position, o.reference_velocity, o.reference_acceleration,
            o.tracking_error, o.funnel_lower, o.funnel_upper, float(o.shifting), o.auxiliary,
            o.lumped_estimate, o.adaptive_estimate, o.torque_unsaturated, o.torque_saturated,
            o.funnel_violation))

    def interaction(self, ns: int, rec, accepted: bool) -> None:
        self._interaction(self._encode_interaction(
            ns, rec.assist_torque, rec.muscle_torque, rec.tremor_torque,
            (rec.endpoint[0], rec.endpoint[1], 0.0), rec.motor_torque,
            rec.movement_capability, accepted))

    def frame(self, step: int, rec, ns: int, a) -> None:
        """/tf and the markers of ``step``; ``a``: the AssistCommand the plant applied, as the
        plant reads its AssistReference."""
        d = a.endpoint_desired
        reference = wire.AssistReferenceView(
            ns, a.position, a.velocity, a.assist_torque, a.cycle, float(a.cycle_duration),
            wire.PointView(float(d[0]), float(d[1]), 0.0))
        tf, markers = self._graph.frames.frame(step, rec, reference)
        self._tf(tf)
        self._markers(markers)

    def status(self, node: str, ns: int, answered: int, undecodable: dict) -> None:
        self._diag(encode_diagnostic_array(ns, [(
            _OK, f"ulpes_control: {node}", "lock-step", "",
            {"answered_steps": answered, **undecodable})]))

    def plant_status(self, ns: int, level: int, values: dict) -> None:
        self._diag(encode_diagnostic_array(ns, [(level, "ulpes_sim: plant", "lock-step",
                                                 "pybullet", values)]))


def _drop(data: bytes) -> None:
    pass


@contextlib.contextmanager
def no_cyclic_gc():
    """No cyclic garbage collection in the block (a run, its summary): the models make no
    reference cycles (about 10 objects collected over a 40 s run), while the collector's passes
    over what a run keeps (its outputs, 40 001 per topic without a recording) cost ~0.6 s of a
    40 s Case-3 run's 5 s. Reference counting still frees everything else as it goes. Nested
    blocks leave it to the outermost to turn collection back on."""
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


def record(values: dict, folder: Path, scenario_text: bytes | None = None,
           deadline: float | None = None) -> Outcome:
    """One direct run of ``values`` (effective parameters, as run_sim writes them) recorded
    into the bag folder ``folder`` as the graph's recorder records it (the run metadata of
    ``recorder.run.info``; ``scenario_text`` attached as the scenario). A node that does not
    start: ``Outcome.failure`` and no bag. Refused: :class:`Refused`."""
    return run(values, folder, scenario_text, deadline)[0]


def run(values: dict, folder: Path | None, scenario_text: bytes | None = None,
        deadline: float | None = None):
    """:func:`record` into ``folder``, or with ``folder`` None no bag: the run kept as the
    columns its bag would give (``direct_columns``). Returns (Outcome, the
    ``ulpes_record.run_columns.RunColumns`` of the run without a bag, else None)."""
    graph = DirectGraph(values)
    if graph.failure is not None:
        outcome = Outcome(1, *graph.failure)
        outcome.failure = graph.failure
        return outcome, None
    recorder = values.get("recorder") or {}
    run_info = json.loads(recorder.get("run.info") or "{}")
    if folder is None:
        from ulpes_bringup.direct_columns import ColumnsOut

        publishers = graph.publishers()
        collected = ColumnsOut(graph, *recorded_topics(recorder, publishers), publishers)
        try:
            with no_cyclic_gc():
                outcome = graph.run(collected, deadline)
                columns = collected.run_columns(
                    run_info, None if scenario_text is None
                    else scenario_text.decode(errors="replace"), {"engine": "direct"})
                del collected  # the models' outputs, before the collector sees them
        finally:
            graph.close()
        outcome.dt = graph.plant.dt
        return outcome, columns
    recording = None
    try:
        recording = _Recording(folder, recorder, graph.publishers(), scenario_text, run_info)
        with no_cyclic_gc():
            outcome = graph.run(Published(recording.put_for, graph), deadline)
    finally:
        graph.close()
        if recording is not None:
            recording.close({"engine": "direct"})
    outcome.dt = graph.plant.dt
    return outcome, None


# ----- a run folder, as run_sim writes it --------------------------------------------------------
def main(argv=None, repo: Path | None = None, deadline: float | None = None):
    """:func:`run_folder`'s exit status (or :data:`TIMED_OUT`)."""
    return run_folder(argv, repo, deadline)[0]


def run_folder(argv=None, repo: Path | None = None, deadline: float | None = None):
    """:func:`_run_folder` (below), leaving no law behind: a process that makes one run after
    another (a study's warm worker) gives each the laws a fresh process would. No cyclic
    garbage collection until it returns (:func:`no_cyclic_gc`)."""
    from ulpes_control.laws import registry_scope

    with registry_scope(), no_cyclic_gc():
        return _run_folder(argv, repo, deadline)


def _run_folder(argv=None, repo: Path | None = None, deadline: float | None = None):
    """run_sim's command line, run by the direct engine into a run folder as run_sim's
    (params.yaml, bag/, summary.json with the metrics from the bag; ``--no-record``: no bag,
    the metrics from the columns it would give, kept in memory). Returns (run_sim's exit
    status, or :data:`TIMED_OUT` when ``deadline`` (``time.monotonic()``) passed; the run's
    ``RunColumns`` with ``--no-record``, else None). Refuses (status 2) what the engine cannot
    make equal to the graph, naming why."""
    from ulpes_bringup import run as run_sim
    from ulpes_bringup.scenario import ScenarioError, default_scenarios_dir
    from ulpes_bringup.validate import model_differences

    repo = Path(repo) if repo is not None else default_scenarios_dir().parent
    t_wall0 = time.monotonic()
    args = run_sim.parse_args(argv)
    refused = None
    if args.nodes is not None or args.join:
        here, error = run_sim.local_nodes(args)
        refused = error or refusal({}, nodes=here)
    elif args.live is not None:
        refused = refusal({}, live=True)
    elif args.discovery is not None:
        refused = "--discovery joins hosts through DDS, which the direct engine has none of"
    if refused:
        print(f"run_sim: {refused}; nothing was started", file=sys.stderr)
        return 2, None
    try:
        scenario = run_sim.build_scenario(args, repo)
    except ScenarioError as exc:
        n = len(exc.errors)
        print(f"run_sim: {n} error{'s' if n > 1 else ''} in the parameters; nothing "
              "was started:", file=sys.stderr)
        for line in exc.errors:
            print(f"  {line}", file=sys.stderr)
        return exc.exit_code, None
    args.scenario_name = scenario.name
    law = scenario.get("inner_loop", "law", "uptac")
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = (args.out or repo / "runs" / f"{args.scenario_name}-{law}-{stamp}").resolve()
    if (out / "bag").exists():
        print(f"run_sim: {out / 'bag'} already exists; choose another --out",
              file=sys.stderr)
        return 2, None
    unwritable = run_sim.writable_folder(out)
    if unwritable:
        print(f"run_sim: the run folder {out} cannot be written: {unwritable}; "
              "nothing was started", file=sys.stderr)
        return 2, None
    run_sim.apply_run_settings(scenario.values, args, out, args.scenario_name)
    why = refusal(scenario.values)
    if why:
        print(f"run_sim: the direct engine cannot stand for this graph: {why}; nothing "
              "was started", file=sys.stderr)
        return 2, None
    params_file = scenario.write(out / "params.yaml")
    duration = scenario.get("plant", "duration", 40.0)
    print(f"run_sim: scenario {args.scenario_name}, law {law}, {duration:g} s sim, "
          f"direct engine\nrun_sim: run folder {out}", flush=True)
    differences = model_differences(scenario.values)
    if differences:
        print("run_sim: notice: the controllers' model differs from the plant: "
              + "; ".join(differences), flush=True)
    run_info = json.loads(scenario.values["recorder"]["run.info"])
    run_info["engine"] = "direct"
    scenario.values["recorder"]["run.info"] = json.dumps(run_info)

    folder = None if args.no_record else out / "bag"
    outcome, columns = run(scenario.values, folder, params_file.read_bytes(), deadline)
    wall = time.monotonic() - t_wall0

    failure = outcome.failure
    diverged = outcome.reason if outcome.code == 3 else None
    interrupted = outcome.interrupted or outcome.timed_out
    summary = {"scenario": args.scenario_name, "law": law, "run_folder": str(out),
               "engine": "direct",
               "status": run_sim.run_status(failure, diverged, interrupted),
               "wall_time": round(wall, 2)}
    if diverged:
        summary["diverged"] = diverged
    if differences:
        summary["model_differences"] = differences
    if outcome.wall_s > 0 and outcome.steps:
        summary["real_time_factor"] = round(outcome.steps * outcome.dt / outcome.wall_s, 2)
    if failure:
        print(f"run_sim: node '{failure[0]}' failed: {failure[1]}", file=sys.stderr)
    elif diverged:
        print(f"run_sim: {diverged}", file=sys.stderr)
    if failure is None:  # the metrics of the bag, or of its columns held here
        run_sim.finish_summary(summary, out, plots=not args.no_plots and columns is None
                               and summary["status"] == "ok", steps=outcome.steps or None,
                               bag=columns)
    else:
        (out / "summary.json").write_text(json.dumps(summary, indent=2,
                                                     default=run_sim._json_default))
    run_sim._print_summary(summary)
    if outcome.timed_out:
        return TIMED_OUT, columns
    return run_sim.EXIT_STATUS.get(summary["status"].split(":")[0], 1), columns


if __name__ == "__main__":
    sys.exit(main())
