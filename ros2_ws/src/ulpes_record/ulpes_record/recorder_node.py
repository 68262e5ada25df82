"""Recorder node: every topic of the graph, byte-exact, into a rosbag2-style MCAP bag.

A thin rclpy adapter around :class:`~ulpes_record.bag_sink.BagSink` (the writing thread) and
:class:`~ulpes_record.bag_writer.BagWriter` (the file format):

* subscribes with ``raw=True`` (exact wire bytes, no per-type code; rclpy's serialize_message
  would add uninitialised padding that rosbags rejects) to the topics of parameter
  ``record.topics`` at start, and every ``record.discovery_period`` (wall time) to any other
  topic that appeared;
* requests reliable, keep-last 10000 (a 1 kHz lock-step graph loses nothing while the writer
  thread catches up) and transient-local (what the graph's publishers offer: a recorder that
  matches a publisher a little late still gets the first messages); a subscription whose
  publishers offer less (best effort / volatile) is re-created with what they offer;
* stores the publishers' offered QoS per topic, the scenario YAML (attachment) and the run info
  (metadata record ``ulpes_sim.run``) in the bag;
* offers what it has written on ``/ulpes/recorder/progress`` (``progress.publish``;
  ``ulpes_common.recorder_gate``): the lock-step plant runs at most ``topics.RECORD_WINDOW``
  steps ahead of it, so a recorder that is slow or stopped for a while loses nothing. Hosted
  with the plant (one process) it offers none: it takes the plant's payloads at their
  publishers and its writer process gets every one (a stopped writer blocks the shipping, the
  queue waits in memory), so no history can drop a step and the plant runs unheld;
* on SIGINT/SIGTERM keeps taking messages until the middleware queues are empty, then closes the
  bag (summary, footer, metadata.yaml) and exits 0. After a SIGKILL all completed chunks remain
  readable (``bag_reader`` reads files without a summary);
* a write that fails (a full disk, a file-size limit) stops the run at once, named:
  ``disk full after N steps (<file>)`` (its outcome, ``ulpes_common.outcome``), exit status 1;
  the bag keeps its completed chunks.
"""
from __future__ import annotations

import collections
import json
import os
import signal
import socket
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from ulpes_common import topics as graph
from ulpes_common import wire
from ulpes_common.node_runtime import (
    detach_time_sources,
    make_executor,
    read_clock_raw,
    request_shutdown,
)
from ulpes_common.outcome import EXIT_FAILED, report
from ulpes_common.paramspec import ParameterError, ParamSpec
from ulpes_common.recorder_gate import encode_progress
from ulpes_common.ros_params import declare_parameters, fail, refuse_undeclared

from . import __version__
from .bag_process import ProcessBagSink
from .bag_sink import CLOCK_TYPE, BagSink
from .bag_writer import (
    COMPRESSIONS,
    DURATION_INFINITE,
    BagExistsError,
    BagWriter,
    DefinitionNotFoundError,
    message_definition,
    qos_profile_dict,
)
from .live_node import live_parameters, start_live_server
from .topic_entries import DEFAULT_TOPICS, message_class, parse_topic_entry

#: Before these all have matched publishers the graph must not start: what the graph publishes
#: before the recorder matched it is lost once it falls out of the publishers' history (or, for a
#: short run, when the publisher exits). The default is every topic of the graph's table
#: (``topics.recorder_ready_topics``); run_sim names those of the nodes and display settings of
#: its run. Only topics the recorder records count (``record.topics``).
READY_TOPICS = tuple(graph.recorder_ready_topics(("plant", "outer_loop", "inner_loop")))

PARAMETERS = (
    ParamSpec("bag.output_dir", "", "bag folder to create (must not hold a bag); empty: "
              "./ulpes_bag_<date>_<time>", ""),
    ParamSpec("record.topics", list(DEFAULT_TOPICS), "topics subscribed at start, each "
              "'/name:pkg/msg/Type' or '/name' (type taken from the graph once it publishes)", ""),
    ParamSpec("record.discovery_period", 0.5, "wall-time period of the check for new topics "
              "(0: record only `record.topics`)", "s", 0.0, 60.0),
    ParamSpec("bag.chunk_size", 1 << 20, "MCAP chunk size; bounds what a SIGKILL can lose", "B",
              4096, 1 << 28),
    ParamSpec("bag.compression", "zstd", "MCAP chunk compression", "", choices=tuple(COMPRESSIONS)),
    ParamSpec("bag.writer", "process", "where MCAP records are built and compressed: a child "
              "process (off the graph's interpreter lock; the bag stays complete if the recorder "
              "dies) or a thread of the recorder's process", "", choices=("process", "thread")),
    ParamSpec("run.scenario_name", "", "scenario name stored in the bag", ""),
    ParamSpec("run.scenario_file", "", "scenario/params YAML to attach to the bag (empty: none)",
              ""),
    ParamSpec("run.info", "{}", "JSON object stored in the bag (law, seed, command line, ...)", ""),
    ParamSpec("ready.wait_for_topics", list(READY_TOPICS), "topics that must each have a "
              "publisher, every one of them matched by our subscription, before `ready.topic` is "
              "offered", ""),
    ParamSpec("ready.topic", graph.RECORDER_READY, "std_msgs/msg/Empty publisher created "
              "when the recorder is ready: a node can wait for it before its first step (no "
              "message lost to slow discovery); empty: none", ""),
    ParamSpec("progress.publish", True, f"offer what has been written on "
              f"{graph.RECORDER_PROGRESS}: the lock-step plant then runs at most "
              f"{graph.RECORD_WINDOW} steps ahead of this recorder and no step is lost however "
              "slow it is (hosted with the plant it offers none: nothing can be lost there); "
              "false: it never holds the graph and may lose steps"),
    # The live view (run_sim --live) served from here, where every message already arrives:
    # no extra subscriber on the graph's per-step topics (see live_node).
    *live_parameters(),
)

#: Old names of renamed parameters -> their names now (refused with that hint).
RENAMED_PARAMS = {"output_dir": "bag.output_dir", "chunk_size": "bag.chunk_size",
                  "compression": "bag.compression", "topics": "record.topics",
                  "discovery_period": "record.discovery_period",
                  "scenario_name": "run.scenario_name", "scenario_file": "run.scenario_file",
                  "run_info": "run.info"}

#: Subscriber history: deep enough that a 1 kHz topic can wait ~10 s for the writer thread.
RECORDER_DEPTH = 10000
_READY_PERIOD = 0.05   # s (wall) between checks of the ready condition
_POLL_PERIOD = 0.005   # s (steady) between takes of a standalone recorder's readers: ~5
                       # messages a topic at a 1 kHz step, far below RECORDER_DEPTH
_DRAIN_IDLE = 0.2      # s without a message that means "middleware queues are empty"
_DRAIN_MAX = 5.0       # s: give up draining after this long (a graph still publishing)
_PROGRESS_PERIOD = 0.005  # s (steady) between progress and failure checks of a hosted recorder
                          # (standalone: each poll)
_INFINITE_NS = 2147483647 * 1_000_000_000  # Fast DDS reports "infinite" as 2^31-1 s + ...


def _duration_dict(duration) -> dict:
    ns = duration.nanoseconds
    if ns <= 0 or ns >= _INFINITE_NS:  # 0 = "unspecified"/default in rmw = infinite
        return dict(DURATION_INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def offered_qos(profile: QoSProfile) -> dict:
    """A publisher's QoS in rosbag2's offered_qos_profiles form."""
    return qos_profile_dict(
        history=profile.history.name.lower(), depth=profile.depth,
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline=_duration_dict(profile.deadline), lifespan=_duration_dict(profile.lifespan),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=_duration_dict(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def requested_qos(publisher_profiles: list[QoSProfile]) -> QoSProfile:
    """Reliable / transient-local unless some publisher offers less (then what it offers)."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles)
    transient = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORDER_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient
                      else DurabilityPolicy.VOLATILE,
                      liveliness=LivelinessPolicy.AUTOMATIC)


def _following_clock(put_clock, set_sim_time, node, drops: wire.DropCounts):
    """``put_clock`` that also sets the node's sim time to each /clock payload it records whose
    value is the run's clock (``bag_sink.RunClock``, what ``put_clock`` returns). A payload that
    is no Clock is recorded as it came and leaves the clock where it was (counted in ``drops``,
    logged); so does a Clock of a wild value (an outside publisher's random bytes)."""
    refuse = wire.raw_callback(node, graph.CLOCK, wire.clock_ns, lambda _ns: None, drops)

    def put_and_follow(item: tuple[int, bytes]) -> None:
        ns = put_clock(item)
        if ns is None:
            refuse(item[1])  # counts and logs it if it does not decode
        else:
            set_sim_time(ns)

    return put_and_follow


class _Recording:
    """One recorded topic: its subscription and the sink key its bytes are queued under."""

    __slots__ = ("topic", "type_name", "definition", "msg_class", "subscription", "qos", "key",
                 "received", "live", "tapped", "in_flight")

    def __init__(self, topic, type_name, definition, msg_class):
        self.topic, self.type_name, self.definition = topic, type_name, definition
        self.msg_class = msg_class
        self.subscription = None
        self.qos: QoSProfile | None = None
        self.key: int | None = None
        self.received = 0
        self.live = None  # the live view's callback for this topic, if it runs here
        self.tapped = False  # its bytes come from this process's publishers (topics.add_local_tap)
        # tapped and also subscribed (others publish too): payloads of ours not yet delivered
        self.in_flight: collections.Counter | None = None


class Recorder(Node):
    """``standalone``: in a process of its own (``main``), where no host shares a time source."""

    def __init__(self, *, standalone: bool = False):
        super().__init__("recorder")
        p = declare_parameters(self, PARAMETERS)
        refuse_undeclared(self, RENAMED_PARAMS)
        self._params = p
        try:
            self._run_info = json.loads(p["run.info"])
            if not isinstance(self._run_info, dict):
                raise ValueError("not an object")
        except ValueError:
            fail(self, ParameterError("run.info", p["run.info"], "a JSON object"))
        try:
            wanted = [parse_topic_entry(e) for e in p["record.topics"]]
        except ValueError as exc:
            fail(self, ParameterError("record.topics", list(p["record.topics"]),
                                      f"'/name[:pkg/msg/Type]' ({exc})"))
        scenario_text = None
        if p["run.scenario_file"]:
            try:
                scenario_text = Path(p["run.scenario_file"]).read_bytes()
            except OSError as exc:
                fail(self, ParameterError("run.scenario_file", p["run.scenario_file"],
                                          f"a readable file ({exc.strerror})"))
        folder = p["bag.output_dir"] or datetime.now().strftime("ulpes_bag_%Y%m%d_%H%M%S")
        try:
            if p["bag.writer"] == "process":  # the writing off this process's interpreter lock
                self._sink = self._bag = ProcessBagSink(folder, chunk_size=p["bag.chunk_size"],
                                                        compression=p["bag.compression"])
            else:
                self._bag = BagWriter(folder, chunk_size=p["bag.chunk_size"],
                                      compression=p["bag.compression"])
                self._sink = BagSink(self._bag)
        except (BagExistsError, OSError) as exc:
            fail(self, ParameterError("bag.output_dir", folder, f"a new bag folder ({exc})"))
        self._store_run_info(scenario_text)
        self._sink.start()
        self._live = start_live_server(self, p) if p["live.port"] >= 0 else None
        self.failure: str | None = None  # why the recording stopped (a failed write)
        self.exit_code = 0
        self.on_stop = None  # standalone: ends main()'s spin (a failure)
        # What has been written, for the lock-step plant's gate (ulpes_common.recorder_gate);
        # first "nothing yet", so that a plant that matches us holds at the window at most. Not
        # for a plant hosted with us: its payloads reach the bag without a history to outrun.
        self._progress = None
        self._progress_sent = "never"
        self._progress_id = f"{socket.gethostname()}/{os.getpid()}{self.get_fully_qualified_name()}"
        if p["progress.publish"] and not set(graph.GATED_TOPICS) <= graph.local_delivery_topics():
            from std_msgs.msg import Header
            self._progress = graph.create_table_publisher(self, Header, graph.RECORDER_PROGRESS)
            self._report_progress()

        # Standalone and on sim time, the node's clock follows the /clock it records: rclpy's
        # TimeSource would add a second, typed /clock reader (one more delivery from the plant's
        # process and a message conversion, every step). Hosted, the host shares its one source.
        self._set_sim_time = None
        self.undecodable = wire.DropCounts()  # /clock payloads that set no clock
        # Standalone, the readers are taken on a timer, not per message (PolledRawReader).
        self._polled: list = []
        self._poll_timer = (self.create_timer(_POLL_PERIOD, self._poll,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
                            if standalone else None)
        if standalone:
            if any(name == graph.CLOCK for name, _ in wanted):
                self._set_sim_time = detach_time_sources([self])
            else:
                read_clock_raw(self)
        self._recordings: dict[str, _Recording] = {}
        self._pending: dict[str, None] = {}  # listed without a type: wait for the graph
        # Recorders' progress is plumbing between them and the plant, not the run.
        self._ignored: set[str] = {graph.RECORDER_PROGRESS}
        for name, type_name in wanted:
            if type_name is None:
                self._pending[name] = None
            else:
                self._record(name, type_name)
        # Wall-time timer (the node runs on /clock): discovery, QoS adaptation, and a regular
        # return to Python so that our signal handler runs even while no message arrives.
        self._discover_all = p["record.discovery_period"] > 0
        self._discovery = self.create_timer(p["record.discovery_period"] or 0.5, self._discover,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._discover()
        self._ready_publisher = None
        self._ready_timer = None
        self._ready_topics = self.ready_topics()
        skipped = [t for t in p["ready.wait_for_topics"] if t and t not in self._ready_topics]
        if skipped:
            self.get_logger().info(f"ready gate: not waiting for {skipped} (not recorded)")
        if p["ready.topic"]:
            self._ready_timer = self.create_timer(_READY_PERIOD, self._check_ready,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        # Standalone, each poll reports; hosted, a timer of its own (the writing side's
        # progress and failure arrive on other threads).
        self._progress_timer = (None if standalone else self.create_timer(
            _PROGRESS_PERIOD, self._report_progress, clock=Clock(clock_type=ClockType.STEADY_TIME)))
        discovery = (f"every {p['record.discovery_period']:g} s" if self._discover_all
                     else "off")
        self.get_logger().info(
            f"recording {len(self._recordings)} topics to {self._bag.folder} "
            f"(chunks {p['bag.chunk_size']} B, {p['bag.compression']}; discovery {discovery})")

    # --- bag content -------------------------------------------------------------------------
    def _store_run_info(self, scenario_text: bytes | None) -> None:
        p = self._params
        info = {"recorder": f"ulpes_record {__version__}",
                "scenario_name": p["run.scenario_name"], "scenario_file": p["run.scenario_file"],
                "started_at": datetime.now().astimezone().isoformat(timespec="seconds")}
        for key, value in self._run_info.items():
            info[str(key)] = value if isinstance(value, str) else json.dumps(value)
        info["run_info"] = p["run.info"]
        self._bag.add_metadata("ulpes_sim.run", info)
        self._bag.set_custom_data({k: info[k] for k in ("scenario_name", "law", "seed")
                                   if k in info})
        if scenario_text is not None:
            self._bag.add_attachment("scenario.yaml", scenario_text, "application/yaml",
                                     create_time_ns=time.time_ns())

    # --- subscriptions -----------------------------------------------------------------------
    def _record(self, topic: str, type_name: str) -> None:
        try:
            msg_class = message_class(type_name)
            definition = message_definition(type_name)
        except (ImportError, AttributeError, DefinitionNotFoundError) as exc:
            if topic not in self._ignored:
                self._ignored.add(topic)
                self.get_logger().warn(f"not recording {topic}: type {type_name} unknown ({exc})")
            return
        rec = _Recording(topic, type_name, definition, msg_class)
        if self._live is not None:
            rec.live = self._live.add_topic(topic, type_name, definition)
        self._recordings[topic] = rec
        # Hosted with the graph (one process): the graph's raw topics are taken at the source,
        # from the publishers of this process; a subscription only if others publish too.
        record = self._on_bytes(rec)

        def tap(data: bytes, rec=rec, record=record) -> None:
            record(data)
            if rec.in_flight is not None:  # its DDS copy will reach our subscription too
                rec.in_flight[data] += 1

        if graph.add_local_tap(topic, tap):
            rec.tapped = True
            return
        self._subscribe(rec, [i.qos_profile for i in self.get_publishers_info_by_topic(topic)])

    def _on_bytes(self, rec: _Recording):
        """The callback that records one payload of ``rec``'s topic."""
        put = self._sink.put_clock if rec.type_name == CLOCK_TYPE else self._sink.put
        if rec.type_name == CLOCK_TYPE and rec.topic == graph.CLOCK and self._set_sim_time:
            put = _following_clock(put, self._set_sim_time, self, self.undecodable)
        if rec.topic == graph.CLOCK and self._poll_timer is None and self._progress is not None:
            put = self._reporting(put)

        def on_message(data: bytes, rec=rec, put=put, live=rec.live) -> None:
            if rec.key is None:
                self._register(rec)
            rec.received += 1
            put((rec.key, data))
            if live is not None:
                live(data)

        return on_message

    def _subscribe(self, rec: _Recording, publisher_profiles: list) -> None:
        qos = requested_qos(publisher_profiles)
        if rec.topic == graph.ROSOUT:
            qos.depth = 1000  # rcl's rosout publishers keep 1000 (transient local, 10 s lifespan)
        if isinstance(rec.subscription, graph.PolledRawReader):
            self._polled.remove(rec.subscription)
            rec.subscription.destroy()
        elif rec.subscription is not None:
            self.destroy_subscription(rec.subscription)
        rec.qos = qos
        record = self._on_bytes(rec)
        callback = record
        # Tapped but none of ours publish it (the outer loop on another host): transient-local
        # as for any topic, or its latched start-up message would be lost.
        if rec.tapped and graph.local_publishers(rec.topic):
            # Ours are tapped already; the subscription is for the others'. It gets ours too
            # (rclpy 7.1.6's EventsExecutor cannot give the publisher's GID: SystemError), so
            # each payload of ours is dropped once when its copy arrives. Volatile: a replay of
            # our writers' history would arrive long after its payloads were counted.
            qos.durability = DurabilityPolicy.VOLATILE
            in_flight = rec.in_flight = collections.Counter()

            def callback(data: bytes, record=record, in_flight=in_flight) -> None:
                if in_flight[data]:
                    in_flight[data] -= 1
                    if not in_flight[data]:
                        del in_flight[data]
                else:
                    record(data)

        if self._poll_timer is not None:
            rec.subscription = graph.PolledRawReader(self, rec.msg_class, rec.topic, callback, qos)
            self._polled.append(rec.subscription)
            return
        rec.subscription = graph.create_graph_subscription(self, rec.msg_class, rec.topic,
                                                           callback, qos, raw=True, local=False)

    def _poll(self) -> None:
        for reader in self._polled:
            reader.take_all()
        self._report_progress()

    # --- progress and failure ----------------------------------------------------------------
    def _reporting(self, put):
        """Hosted without the plant (it runs in another process): ``put`` of /clock that also
        offers new progress, once per step on the executor's thread (with the graph's drains
        running back to back a timer alone came ~10 times a second, and the plant would wait
        at the window)."""
        sink = self._sink

        def put_and_report(item) -> None:
            put(item)
            if sink.confirmed_ns != self._progress_sent:
                self._report_progress()

        return put_and_report

    def _report_progress(self) -> None:
        """Offer what the writing side confirmed, when it advanced; stop on a failed write."""
        sink = self._sink
        if sink.failure is not None:
            self._fail_recording(sink.failure)
            return
        confirmed = sink.confirmed_ns
        if confirmed != self._progress_sent and self._progress is not None:
            self._progress_sent = confirmed
            self._progress.publish(encode_progress(self._progress_id, confirmed))

    def _fail_recording(self, reason: str) -> None:
        """The bag cannot be written on: stop the run now, naming why (its outcome)."""
        if self.failure is not None:
            return
        self.failure = reason
        self.exit_code = EXIT_FAILED
        self.get_logger().error(f"recording stopped: {reason}; stopping the run (the bag keeps "
                                "its completed chunks)")
        report(self.get_name(), EXIT_FAILED, reason)
        if self._poll_timer is not None:
            self._poll_timer.cancel()
        if self._progress_timer is not None:
            self._progress_timer.cancel()
        if self.on_stop is not None:  # standalone: main() ends its spin
            self.on_stop()
        else:  # hosted: the host ends the run
            request_shutdown(self, EXIT_FAILED)

    def _external_publishers(self, rec: _Recording) -> int:
        """Publishers of a tapped topic outside this process (a user's client, another graph)."""
        return self.count_publishers(rec.topic) - len(graph.local_publishers(rec.topic))

    def _register(self, rec: _Recording) -> None:
        """First message of a topic: write its channel with the publishers' offered QoS."""
        offered = [offered_qos(i.qos_profile) for i in self.get_publishers_info_by_topic(rec.topic)]
        # Gated only while a plant waits for our progress: else the writer has nothing to answer.
        rec.key = self._sink.register(rec.topic, rec.type_name, rec.definition, offered,
                                      gated=self._progress is not None
                                      and rec.topic in graph.GATED_TOPICS)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            rec = self._recordings.get(topic)
            if rec is not None and rec.tapped and rec.subscription is None:
                if self._external_publishers(rec) > 0:
                    self.get_logger().info(f"{topic}: a publisher outside this process; "
                                           "subscribing to it too")
                    self._subscribe(rec, [i.qos_profile for i in
                                          self.get_publishers_info_by_topic(topic)])
                continue
            if rec is not None:
                # Only a publisher we do not match can need a re-subscription: two cheap counts
                # instead of get_publishers_info_by_topic per topic and period (that was 10 % of
                # the one-process graph's time, issue 9).
                if rec.subscription.get_publisher_count() < self.count_publishers(topic):
                    self._adapt(rec)
                continue
            if topic in self._ignored or (not self._discover_all and topic not in self._pending):
                continue
            if len(types) != 1:
                self._ignored.add(topic)
                self.get_logger().warn(f"not recording {topic}: several types {types}")
                continue
            self._pending.pop(topic, None)
            self._record(topic, types[0])
            if topic in self._recordings:
                self.get_logger().info(f"recording {topic} ({types[0]}), appeared later")

    def _adapt(self, rec: _Recording) -> None:
        """Re-create a subscription its publishers cannot serve (they offer less than we ask)."""
        profiles = [i.qos_profile for i in self.get_publishers_info_by_topic(rec.topic)]
        if not profiles:
            return
        wanted = requested_qos(profiles)
        if rec.tapped and graph.local_publishers(rec.topic):  # see _subscribe
            wanted.durability = DurabilityPolicy.VOLATILE
        if (wanted.reliability, wanted.durability) != (rec.qos.reliability, rec.qos.durability):
            self.get_logger().info(
                f"{rec.topic}: publishers offer {wanted.reliability.name.lower()}/"
                f"{wanted.durability.name.lower()}; re-subscribing with that")
            self._subscribe(rec, profiles)

    # --- readiness -----------------------------------------------------------------------------
    def ready_topics(self) -> list[str]:
        """The topics of ``ready.wait_for_topics`` that we record (one we do not record cannot be
        lost from the bag)."""
        wanted = set(self._recordings) | set(self._pending)
        return [t for t in self._params["ready.wait_for_topics"] if t and t in wanted]

    def unmatched_topics(self) -> list[str]:
        """Topics of :meth:`ready_topics` without a publisher, or with one we do not match."""
        missing = []
        for topic in self._ready_topics:
            rec = self._recordings.get(topic)
            publishers = self.count_publishers(topic)
            if rec is None or publishers == 0:
                missing.append(topic)
            elif rec.subscription is None:  # tapped: ours are; others need the subscription
                if self._external_publishers(rec) > 0:
                    self._discover()
                    missing.append(topic)
            elif rec.subscription.get_publisher_count() < publishers:
                self._adapt(rec)  # an incompatible QoS would never match: fix it now
                missing.append(topic)
        return missing

    def _check_ready(self) -> None:
        if self._ready_publisher is not None or self.unmatched_topics():
            return
        from std_msgs.msg import Empty
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._ready_publisher = graph.create_graph_publisher(self, Empty,
                                                             self._params["ready.topic"], qos)
        self._ready_publisher.publish(Empty())
        self._ready_timer.cancel()
        self.get_logger().info(f"ready: every publisher of {len(self._ready_topics)} "
                               f"topics matched; offering {self._params['ready.topic']}")

    # --- shutdown ----------------------------------------------------------------------------
    def total_received(self) -> int:
        return sum(r.received for r in self._recordings.values())

    def destroy_node(self) -> None:
        for reader in self._polled:  # not the node's own subscriptions: rclpy does not know them
            reader.destroy()
        self._polled.clear()
        super().destroy_node()

    def finish(self) -> int:
        """Close the bag; log and return the number of messages written."""
        if self.context.ok() and self.failure is None:
            try:
                self._poll()  # what arrived since the last poll
            except Exception as exc:  # a reader already gone: close the bag all the same
                self.get_logger().warn(f"last take before closing failed: {exc}")
        if self._live is not None:
            self._live.stop()
        for rec in self._recordings.values():
            if rec.key is None:  # subscribed but silent: still list it in the bag, with 0
                self._register(rec)
        rtf = self._sink.real_time_factor()
        final = {"ulpes_sim.recording": {
            "messages_received": self.total_received(),
            "max_queue_backlog": self._sink.max_backlog,
            "real_time_factor": "" if rtf is None else f"{rtf:.6g}",
            "clock_span": json.dumps(self._sink.clock_span),
            "undecodable_clock": json.dumps(self.undecodable.by_reason),
            "finished_at": datetime.now().astimezone().isoformat(timespec="seconds")}}
        log = self.get_logger()
        try:
            counts = self._sink.close(final)
        except RuntimeError as exc:
            if self.failure is None and self._sink.failure is None:
                raise
            log.error(f"bag {self._bag.folder} not closed ({exc}): it holds its completed "
                      "chunks (scripts/inspect_bag.py repair makes a complete copy)")
            return 0
        if self._progress is not None and self.context.ok():  # we hold the plant no longer
            self._progress.publish(encode_progress(self._progress_id, None, done=True))
        total = sum(counts.values())
        log.info(f"wrote {total} messages on {len(counts)} topics to {self._bag.folder}"
                 + (f" (real-time factor {rtf:.3g})" if rtf else ""))
        for topic in sorted(counts):
            log.info(f"  {topic}: {counts[topic]}")
        return total


def _spin_until_quiet(executor, node: Recorder) -> None:
    """After a stop request: take what the middleware still holds, until nothing arrives."""
    deadline = time.monotonic() + _DRAIN_MAX
    never = Future()
    while time.monotonic() < deadline:
        before = node.total_received()
        executor.spin_until_future_complete(never, timeout_sec=_DRAIN_IDLE)
        if node.total_received() == before:
            return


def main(args=None) -> None:
    # Our own signal handling: rclpy's would shut the context down at once, dropping whatever
    # the middleware still queues for us; we first drain those queues, then close the bag.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = Future()
    signals = {signal.SIGINT: signal.getsignal(signal.SIGINT),
               signal.SIGTERM: signal.getsignal(signal.SIGTERM)}

    def on_signal(signum, _frame):
        if stop.done():  # second signal: give up draining
            raise KeyboardInterrupt
        stop.set_result(signum)

    for sig in signals:
        signal.signal(sig, on_signal)
    node = None
    code = 0
    try:
        node = Recorder(standalone=True)
        node.on_stop = lambda: stop.done() or stop.set_result("failed")
        executor = make_executor("events")
        executor.add_node(node)
        try:
            while not stop.done():  # (rclpy 7.1.6's EventsExecutor never returns without a timeout)
                executor.spin_until_future_complete(stop, timeout_sec=1.0)
            if node.failure is None:
                _spin_until_quiet(executor, node)
        except KeyboardInterrupt:
            pass
        finally:
            node.finish()  # also when a callback raised: the bag is closed either way
        code = node.exit_code
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        for sig, handler in signals.items():
            signal.signal(sig, handler)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
