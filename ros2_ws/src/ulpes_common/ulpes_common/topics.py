"""Topic names and QoS of the ULPES-Sim graph (a contract that tools and tests rely on).

No rclpy import at module level beyond the QoS helper, so the names can be used by ROS-free tools.
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass

CLOCK = "/clock"
EXO_JOINT_STATES = "/ulpes/exo/joint_states"
PATIENT_JOINT_STATES = "/ulpes/patient/joint_states"
INTERACTION = "/ulpes/plant/interaction"
TORQUE_COMMAND = "/ulpes/exo/torque_command"
ASSIST_REFERENCE = "/ulpes/outer/assist_reference"
CYCLE_REPORT = "/ulpes/outer/cycle"
INNER_STATE = "/ulpes/inner/state"
DIAGNOSTICS = "/diagnostics"
ROSOUT = "/rosout"
# Visualisation (the ROS names every viewer knows, and ours for the markers).
ROBOT_DESCRIPTION = "/robot_description"
TF = "/tf"
TF_STATIC = "/tf_static"
VISUALIZATION_MARKERS = "/ulpes/visualization/markers"
PATH_MARKERS = "/ulpes/visualization/path"

EXO_JOINT_NAMES = ("exo_shoulder", "exo_elbow")
PATIENT_JOINT_NAMES = ("patient_shoulder", "patient_elbow")

#: Depth of the graph's publishers' history. Reliable + transient-local with this depth means a
#: subscriber that matches a little late (discovery is asynchronous) still receives every
#: lock-step message, so no step is lost at start-up; ~1 s of sim time at 1 kHz.
GRAPH_HISTORY_DEPTH = 1000
RECORDER_READY = "/ulpes/recorder/ready"
#: What the recorder has written (``ulpes_common.recorder_gate``): the lock-step plant publishes
#: the state of step k + :data:`RECORD_WINDOW` only once every recorder of the run confirmed step
#: k, so no writer's keep-last history (:data:`GRAPH_HISTORY_DEPTH`) drops a step the recorder
#: has not taken yet, however slow it is. A recorder hosted with the plant offers none: it takes
#: the payloads at their publishers, no history lies between them.
RECORDER_PROGRESS = "/ulpes/recorder/progress"
#: Steps the plant may run ahead of what its slowest recorder wrote: half the writers' history,
#: so a sample the shared-memory transport dropped still has half a history to be repaired in.
RECORD_WINDOW = GRAPH_HISTORY_DEPTH // 2
#: The plant's per-step topics: what a recorder's progress covers and ``recording_gaps`` judges
#: (the controllers answer each state before the plant moves on, so their topics are never more
#: than a step ahead of these).
GATED_TOPICS = (CLOCK, EXO_JOINT_STATES, PATIENT_JOINT_STATES, INTERACTION)

# How often a topic is published (the README's "rate" column and the recorder's gates).
PER_STEP = "per-step"    # once per simulation step (1 kHz sim)
PER_CYCLE = "per-cycle"  # when a rehabilitation cycle ends
PERIODIC = "periodic"    # every diagnostics.period of sim time
VISUAL = "visual"        # every 1/visualization.rate of sim time
ONCE = "once"            # at start (latched: transient-local history)


@dataclass(frozen=True)
class Topic:
    """One topic the graph publishes: the node that owns its publisher and what it offers.

    Every publisher of the graph is reliable + transient-local with history ``depth``
    (:meth:`qos`); ``visual`` topics exist only while the plant's ``visualization.rate`` > 0."""

    name: str
    type: str          # "pkg/msg/Type"
    publisher: str     # node name
    rate: str          # PER_STEP, PER_CYCLE, PERIODIC, VISUAL or ONCE
    readers: str       # who reads it (documentation)
    depth: int = GRAPH_HISTORY_DEPTH
    visual: bool = False
    rate_text: str = ""  # README wording of the rate, when the constant is not enough
    raw: bool = False  # its node publishes exact CDR bytes (ulpes_common.cdr_messages, markers)
    also_published_by: tuple = ()  # other nodes with a publisher of it (/diagnostics)
    #: published only by a recorder in another process than the plant's: a recorder hosted
    #: with the plant gets every payload from its publishers and holds no step back
    apart_from_plant: bool = False

    def qos(self):
        return graph_qos(self.depth)


#: What the graph publishes, node by node: the one table that the nodes' publishers
#: (:func:`create_table_publisher`), the recorder's default topics and ready gate, the start-up
#: gates (:func:`startup_topics`) and the README's graph table are made from. A node can publish
#: only a topic listed here; ``tests/test_graph_topics.py`` compares it with the live graph.
PUBLISHED = (
    Topic(CLOCK, "rosgraph_msgs/msg/Clock", "plant", PER_STEP, "recorder, nodes on sim time "
          "(not the outer and inner loop: their clock is the step they answer)", raw=True),
    Topic(EXO_JOINT_STATES, "sensor_msgs/msg/JointState", "plant", PER_STEP, "inner loop",
          raw=True),
    Topic(PATIENT_JOINT_STATES, "sensor_msgs/msg/JointState", "plant", PER_STEP,
          "outer loop, inner loop", raw=True),
    Topic(INTERACTION, "ulpes_msgs/msg/Interaction", "plant", PER_STEP, "outer loop",
          raw=True),
    Topic(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "plant", PERIODIC, "run_sim, tools",
          rate_text="once per sim second (the plant's `diagnostics.period`)",
          also_published_by=("outer_loop", "inner_loop")),
    Topic(ROBOT_DESCRIPTION, "std_msgs/msg/String", "plant", ONCE, "viewers", depth=1,
          visual=True),
    Topic(TF_STATIC, "tf2_msgs/msg/TFMessage", "plant", ONCE, "viewers", depth=1, visual=True),
    Topic(TF, "tf2_msgs/msg/TFMessage", "plant", VISUAL, "viewers", depth=100, visual=True,
          raw=True),
    Topic(VISUALIZATION_MARKERS, "visualization_msgs/msg/MarkerArray", "plant", VISUAL,
          "viewers", depth=100, visual=True, raw=True),
    Topic(ASSIST_REFERENCE, "ulpes_msgs/msg/AssistReference", "outer_loop", PER_STEP,
          "inner loop, plant (patient model)", raw=True),
    Topic(CYCLE_REPORT, "ulpes_msgs/msg/CycleReport", "outer_loop", PER_CYCLE, "recorder"),
    Topic(PATH_MARKERS, "visualization_msgs/msg/MarkerArray", "outer_loop", ONCE, "viewers",
          depth=1, rate_text="at start and every cycle end", raw=True),
    Topic(TORQUE_COMMAND, "ulpes_msgs/msg/JointTorqueCommand", "inner_loop", PER_STEP, "plant",
          raw=True),
    Topic(INNER_STATE, "ulpes_msgs/msg/InnerLoopState", "inner_loop", PER_STEP, "recorder",
          raw=True),
    Topic(RECORDER_READY, "std_msgs/msg/Empty", "recorder", ONCE, "plant (start-up gate)",
          depth=1),
    Topic(RECORDER_PROGRESS, "std_msgs/msg/Header", "recorder", PERIODIC,
          "plant (lock-step gate)", depth=1, raw=True,
          rate_text="when what it wrote advanced, checked every 5 ms (wall); only from a "
                    "recorder in another process than the plant", apart_from_plant=True),
)
TOPICS = {t.name: t for t in PUBLISHED}

#: What each node subscribes to (beyond /clock and parameter services); the start-up gates
#: wait for the publishers of these that run.
SUBSCRIBED = {
    "plant": (TORQUE_COMMAND, ASSIST_REFERENCE),
    "outer_loop": (PATIENT_JOINT_STATES, INTERACTION),
    "inner_loop": (EXO_JOINT_STATES, PATIENT_JOINT_STATES, ASSIST_REFERENCE),
}
#: Topics the plant's display parameters switch on.
_DISPLAY = (ROBOT_DESCRIPTION, TF_STATIC, TF, VISUALIZATION_MARKERS, PATH_MARKERS)

#: Every topic of the graph with its type (what the recorder subscribes to from the start):
#: the table but the recorder's own, and /rosout (every node's log).
GRAPH_TOPICS = {**{t.name: t.type for t in PUBLISHED if t.publisher != "recorder"},
                ROSOUT: "rcl_interfaces/msg/Log"}
#: The display-only topics (a subset of GRAPH_TOPICS: description, frames, markers, path).
VISUALIZATION_TOPICS = {name: TOPICS[name].type for name in _DISPLAY}


def published_topics(nodes, visualization: bool = True,
                     with_plant: bool = False) -> tuple[Topic, ...]:
    """The table's topics that ``nodes`` publish (the visual ones only with ``visualization``;
    with ``with_plant``, the nodes are hosted in the plant's process: no ``apart_from_plant``
    topic)."""
    nodes = set(nodes)
    return tuple(t for t in PUBLISHED if (t.publisher in nodes or nodes & set(t.also_published_by))
                 and (visualization or not t.visual)
                 and not (with_plant and t.apart_from_plant))


def recorder_ready_topics(nodes, visualization: bool = True, recorded=None) -> list[str]:
    """What the recorder must have matched before it offers :data:`RECORDER_READY`: every topic
    the other running ``nodes`` publish (for this visualisation setting) that it records
    (``recorded``: names, None = all). A volatile or short-lived publisher's messages sent before
    the match would otherwise be missing from the bag."""
    wanted = None if recorded is None else set(recorded)
    return [t.name for t in published_topics(set(nodes) - {"recorder"}, visualization)
            if wanted is None or t.name in wanted]


def startup_topics(node: str, nodes, record: bool, others=()) -> list[str]:
    """The topics ``node`` waits for publishers of before its first step (the plant) or answer
    (the others): its inputs published by another running node that is not the plant (the plant
    is the one that starts the step) or by ``others`` (topics a process outside the table
    publishes, e.g. a user's own controller), plus, for the plant of a recorded run, the
    recorder's ready topic."""
    running, others = set(nodes), set(others)
    found = [t for t in SUBSCRIBED.get(node, ()) if t in others or (
        TOPICS[t].publisher in running and TOPICS[t].publisher not in (node, "plant"))]
    if node == "plant" and record:
        found.append(RECORDER_READY)
    return found


def graph_qos(depth: int = GRAPH_HISTORY_DEPTH):
    """QoS of every per-step *publisher*: reliable, transient-local, keep-last ``depth``.

    Transient-local costs nothing on the per-step path and lets a transient-local reader that
    joins late (the recorder, a tool) still get the last ``depth`` messages; it is compatible
    with readers of any durability."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: Topics only the plant publishes: the graph's readers of them are transient-local.
PLANT_STATE_TOPICS = frozenset((EXO_JOINT_STATES, PATIENT_JOINT_STATES, INTERACTION))


def subscription_qos(depth: int = GRAPH_HISTORY_DEPTH, topic: str | None = None):
    """QoS of a per-step *subscription* of the graph's nodes: reliable, keep-last ``depth``;
    **volatile**, except on the plant's state topics (:data:`PLANT_STATE_TOPICS`).

    A volatile reader matches volatile and transient-local writers alike, so a client written
    like the rclpy tutorials (``create_publisher(T, topic, 10)``: reliable, volatile) is heard on
    the topics a user's own controller or outer loop publishes (torque command, assist
    reference); a transient-local reader would not match it. Volatile readers get only what is
    published after the match, so the graph's nodes publish a topic's first message only once
    their writer matched every reader of it (see ``unmatched_readers``).

    The state topics are published by the plant alone, always transient-local, so their readers
    are transient-local: a reader whose discovery reaches the plant late still gets step 0 from
    the writer's history. The writer-side gate alone lost step 0 when a controller's writer was
    discovered before its readers (seen under load in CI)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic in PLANT_STATE_TOPICS
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def unmatched_readers(node, writers) -> list[str]:
    """Topics of ``writers`` ({topic: Publisher}) with a reader in the graph that the writer
    has not matched yet (a message published now would not reach it)."""
    return [t for t, w in writers.items() if w.get_subscription_count() < node.count_subscribers(t)]


def create_graph_publisher(node, msg_type, topic: str, qos=None):
    """``node.create_publisher`` for a graph topic (QoS default :func:`graph_qos`), without
    rclpy's default QoS-event handlers.

    rclpy attaches incompatible-QoS/type handlers to every endpoint unless told otherwise; they
    only log, and they sit on the rmw_fastrtps listener/executor lock path that has deadlocked at
    1 kHz (ros2/rmw_fastrtps#890). Every node of the graph creates its endpoints here."""
    from rclpy.event_handler import PublisherEventCallbacks

    return node.create_publisher(
        msg_type, topic, graph_qos() if qos is None else qos,
        event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def create_table_publisher(node, msg_type, topic: str):
    """The publisher of a topic of :data:`PUBLISHED`, with the table's QoS (see
    :func:`create_graph_publisher`). A topic missing from the table is refused: every gate and
    document made from the table would miss it.

    With local taps on (:func:`enable_local_taps`, :func:`enable_local_delivery`: the
    one-process graph) the publisher of a ``raw`` topic also hands every payload it publishes to
    the process's taps and in-process readers."""
    spec = TOPICS.get(topic)
    if spec is None:
        raise KeyError(f"{topic} is not in ulpes_common.topics.PUBLISHED: add it there (name, "
                       "type, publisher, rate) so that the recorder's ready gate, the start-up "
                       "gates and the README's graph table know it")
    publisher = create_graph_publisher(node, msg_type, topic, spec.qos())
    if not spec.raw:
        return publisher
    if _local is None:
        return RawPublisher(publisher)
    _local.publishers.setdefault(topic, []).append((node.get_name(), node.get_namespace()))
    return RawPublisher(publisher, _local.taps.setdefault(topic, []),
                        _local.readers.setdefault(topic, []), _local,
                        contained=topic in _local.contained)


def raw_sender(publisher):
    """``publish_raw`` of an rclpy Publisher's native handle: what ``Publisher.publish(bytes)``
    calls after its ``with self.handle`` and two ``isinstance`` checks, which cost as much again
    (measured here: 4.6–5.1 µs a message through rclpy 7.1.6's wrapper, 2.4 µs direct; seven
    messages a step). A publisher without that handle (a stand-in) is called as is. A destroyed
    handle raises rclpy's error, as the wrapper does."""
    send = getattr(getattr(publisher, "handle", None), "publish_raw", None)
    return send if send is not None else publisher.publish


def _native_subscription_count(publisher):
    """The DDS match count of an rclpy Publisher, from its native handle (0.3 µs; rclpy's
    wrapper takes 1.1 µs); a stand-in's own ``get_subscription_count`` without one."""
    count = getattr(getattr(publisher, "handle", None), "get_subscription_count", None)
    return count if count is not None else publisher.get_subscription_count


class RawPublisher:
    """The publisher of a raw topic (:func:`create_table_publisher`): publishes CDR bytes only
    (``ulpes_common.cdr_messages``), straight to the native handle (:func:`raw_sender`).

    With local taps on (the one-process graph) it also gives each payload to this process's taps
    (the hosted recorder takes the bytes at the source) and queues it for the process's
    in-process readers (:func:`enable_local_delivery`): no DDS delivery, take or executor
    dispatch for them. DDS still carries every payload to readers outside the process. Anything
    else of rclpy's Publisher is the wrapped one's, except that the subscription count includes
    the in-process readers.

    ``contained`` (a per-step topic whose every reader in the run is hosted here,
    :func:`contained_topics`): a payload goes to DDS only while a reader outside the process is
    matched. A DDS write costs ~5-7 µs on the graph's thread even with no reader, seven a step.
    A volatile reader that joins later sees exactly what it would have seen: the steps from its
    match on. What differs is a transient-local reader that joins mid-run: the writer's history
    holds only what was written while someone outside listened, so it gets no replay of the
    steps before. No lock-step node and no recorder of the run can be such a reader (they are
    hosted), so neither start-up nor the bag depends on that history."""

    __slots__ = ("_publisher", "_readers", "publish")

    def __init__(self, publisher, taps: list = (), readers: list = (), local=None,
                 contained: bool = False):
        self._publisher, self._readers = publisher, readers
        send = raw_sender(publisher)
        queue = local.queue if local is not None else None
        matched = _native_subscription_count(publisher) if contained else None

        def publish(data: bytes) -> None:
            if type(data) is not bytes:
                raise TypeError(f"{publisher.topic_name} is a raw topic: publish its CDR bytes "
                                "(ulpes_common.cdr_messages), not a message object")
            if matched is None or matched():
                send(data)
            for tap in taps:
                tap(data)
            if readers:
                idle = not queue and not local.draining
                queue.extend([(reader, data) for reader in readers])
                if idle and local.wake is not None:
                    local.wake()

        self.publish = publish

    def get_subscription_count(self) -> int:
        return self._publisher.get_subscription_count() + len(self._readers)

    def __getattr__(self, name):
        return getattr(self._publisher, name)


class LocalSubscription:
    """An in-process reader of a raw topic whose publisher runs in this process (what
    :func:`create_graph_subscription` returns there): its callback gets the publisher's bytes
    from the process's queue, in publication order (:func:`drain_local`)."""

    __slots__ = ("topic_name", "callback")

    def __init__(self, topic: str, callback):
        self.topic_name, self.callback = topic, callback

    def get_publisher_count(self) -> int:
        return len(local_publishers(self.topic_name))


class LocalDelivery:
    """A process's taps, in-process readers and the queue between its publishers and readers
    (one per process: :func:`enable_local_taps`, :func:`enable_local_delivery`)."""

    def __init__(self):
        self.taps: dict[str, list] = {}        # topic -> callbacks(bytes), called at publish
        self.publishers: dict[str, list] = {}  # topic -> [(node name, namespace)] tapped here
        self.readers: dict[str, list] = {}     # topic -> in-process readers' callbacks(bytes)
        self.reader_nodes: dict[str, list] = {}  # topic -> names of the nodes of those readers
        self.delivered: frozenset = frozenset()  # topics read in-process (publisher hosted)
        self.contained: frozenset = frozenset()  # per-step topics all of whose readers are here
        self.queue = collections.deque()       # (callback, bytes) not yet delivered
        self.draining = False
        self.wake = None                       # called when the queue stops being empty

    def drain(self, budget_s: float = 0.002) -> int:
        """Deliver queued payloads in order, also those queued meanwhile, for at most
        ``budget_s`` wall seconds (then ``wake()`` again, so that the executor's timers and DDS
        traffic run between lock-step steps). Returns how many were delivered. A reader's
        exception propagates (the host reports the node); what is left stays queued."""
        queue = self.queue
        if not queue:
            return 0
        popleft, now = queue.popleft, time.monotonic
        end = now() + budget_s
        n = 0
        self.draining = True
        try:
            while queue:
                callback, data = popleft()
                callback(data)
                n += 1
                if now() > end:
                    break
        finally:
            self.draining = False
        if queue and self.wake is not None:
            self.wake()
        return n


_local: LocalDelivery | None = None


def enable_local_taps() -> None:
    """Turn local taps on for this process (before its nodes create their publishers)."""
    global _local
    if _local is None:
        _local = LocalDelivery()


def contained_topics(hosted_nodes, recorder_elsewhere: bool = True) -> frozenset:
    """The per-step raw topics that a process hosting ``hosted_nodes`` publishes and that every
    reader of the run reads in that process: the table's readers (:data:`SUBSCRIBED`) and the
    recorder, which reads every topic, unless ``recorder_elsewhere`` is False (the run has no
    recorder, or hosts it). Their publishers write to DDS only while a reader outside the
    process is matched (:class:`RawPublisher`). A topic with a lock-step reader or the recorder
    in another process is never one of them: that reader relies on the writer's
    transient-local history when discovery matches it late."""
    hosted = set(hosted_nodes)
    result = []
    for t in PUBLISHED:
        if not (t.raw and t.rate == PER_STEP and t.publisher in hosted):
            continue
        readers = {node for node, inputs in SUBSCRIBED.items() if t.name in inputs}
        if recorder_elsewhere or "recorder" in hosted:
            readers.add("recorder")
        if readers <= hosted:
            result.append(t.name)
    return frozenset(result)


def enable_local_delivery(hosted_nodes, wake=None, recorder_elsewhere: bool = True) -> None:
    """In-process delivery for a process that hosts ``hosted_nodes`` (the one-process graph):
    the raw topics those nodes publish reach this process's readers through a queue instead of
    DDS (:func:`drain_local` delivers; ``wake()`` is called when it becomes non-empty).
    Call before the nodes are created. rclpy has no intra-process transport; this is what a
    C++ component container's intra-process communication does for the topics it owns.

    Readers outside the process still get every payload over DDS; on the
    :func:`contained_topics` (``recorder_elsewhere``: whether the run may have a recorder that
    is not among ``hosted_nodes``), once they are matched. A second publisher of one of
    these topics *outside* the process is not heard by this process's nodes (the recorder
    still records it)."""
    enable_local_taps()
    hosted = set(hosted_nodes)
    _local.delivered = frozenset(t.name for t in PUBLISHED if t.raw and t.publisher in hosted)
    _local.contained = contained_topics(hosted, recorder_elsewhere)
    _local.wake = wake


def set_local_wake(wake) -> None:
    """Set the callable :func:`enable_local_delivery`'s queue calls when it stops being empty."""
    if _local is not None:
        _local.wake = wake
        if wake is not None and _local.queue:  # published before there was a wake
            wake()


def drain_local(budget_s: float = 0.002) -> int:
    """:meth:`LocalDelivery.drain` of this process (0 without local delivery)."""
    return _local.drain(budget_s) if _local is not None else 0


def local_delivery_topics() -> frozenset:
    """Topics this process's raw readers get in-process (empty without local delivery)."""
    return _local.delivered if _local is not None else frozenset()


def local_taps_enabled() -> bool:
    return _local is not None


def add_local_tap(topic: str, callback) -> bool:
    """Have ``callback(cdr_bytes)`` called with every payload this process publishes on the raw
    ``topic``, also by publishers created later. False when taps are off or the topic is not
    raw (then subscribe as usual)."""
    spec = TOPICS.get(topic)
    if _local is None or spec is None or not spec.raw:
        return False
    _local.taps.setdefault(topic, []).append(callback)
    return True


def local_reader_nodes(topic: str) -> list[str]:
    """Names of this process's nodes that read ``topic`` in-process (no DDS reader: the ROS
    graph does not show them)."""
    return list(_local.reader_nodes.get(topic, ())) if _local is not None else []


def local_publishers(topic: str) -> list:
    """(node name, namespace) of this process's tapped publishers of ``topic``."""
    return list(_local.publishers.get(topic, ())) if _local is not None else []


def create_graph_subscription(node, msg_type, topic: str, callback, qos=None, raw: bool = False,
                              local: bool = True):
    """``node.create_subscription`` for a graph topic (QoS default :func:`subscription_qos`),
    without the default QoS-event handlers (see :func:`create_graph_publisher`).

    A raw reader of a topic this process publishes with in-process delivery on
    (:func:`enable_local_delivery`) is a :class:`LocalSubscription` instead, unless ``local``
    is False (a reader meant for publishers outside the process, as the recorder's)."""
    if raw and local and _local is not None and topic in _local.delivered:
        reader = LocalSubscription(topic, callback)
        _local.readers.setdefault(topic, []).append(callback)
        _local.reader_nodes.setdefault(topic, []).append(node.get_name())
        return reader
    from rclpy.event_handler import SubscriptionEventCallbacks

    return node.create_subscription(
        msg_type, topic, callback, subscription_qos() if qos is None else qos,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=raw)
class PolledRawReader:
    """A raw DDS reader that is taken from in batches (:meth:`take_all`, on a timer of its node)
    instead of per message by the executor.

    For a reader that needs every message but not at once (the recorder in its own process):
    the EventsExecutor wakes its thread and runs a Python round trip for each message, ~40 µs a
    message here, most of it the wake-up; a poll takes what arrived since the last one in one
    loop. It is the same DDS reader (same QoS, matched and counted as any subscription), but not
    one of the node's ``subscriptions``: destroy it with :meth:`destroy`."""

    def __init__(self, node, msg_type, topic: str, callback, qos):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)  # loads the type support, as create_subscription does
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                              qos.get_c_qos_profile())
        self.topic_name, self.msg_type, self.callback = topic, msg_type, callback

    def get_publisher_count(self) -> int:
        with self.handle:
            return self.handle.get_publisher_count()

    def take_all(self, limit: int = 100_000) -> int:
        """Hand every message the middleware holds (at most ``limit``) to the callback."""
        return take_held(self, limit)

    def destroy(self) -> None:
        self.handle.destroy_when_not_in_use()


def take_held(subscription, limit: int = 100_000) -> int:
    """Hand every payload a raw DDS subscription holds now (at most ``limit``) to its callback,
    ahead of the executor, which later finds nothing left to take for them: how a real-time
    controller that fell behind reads up to the newest state before it answers. An in-process
    reader (:class:`LocalSubscription`) holds nothing: its payloads come from the queue."""
    handle = getattr(subscription, "handle", None)
    if handle is None:
        return 0
    taken = 0
    callback, msg_type = subscription.callback, subscription.msg_type
    with handle:
        take = handle.take_message
        while taken < limit:
            got = take(msg_type, True)
            if got is None:
                break
            callback(got[0])
            taken += 1
    return taken


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (the lock-step key; exact, no floats)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns: int, stamp) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
