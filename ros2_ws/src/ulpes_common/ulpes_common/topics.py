"""Topic names and QoS of the ULPES-Sim graph (a contract that tools and tests rely on).

No rclpy import at module level beyond the QoS helper, so the names can be used by ROS-free tools.
"""
from __future__ import annotations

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

    def qos(self):
        return graph_qos(self.depth)


#: What the graph publishes, node by node: the one table that the nodes' publishers
#: (:func:`create_table_publisher`), the recorder's default topics and ready gate, the start-up
#: gates (:func:`startup_topics`) and the README's graph table are made from. A node can publish
#: only a topic listed here; ``tests/test_graph_topics.py`` compares it with the live graph.
PUBLISHED = (
    Topic(CLOCK, "rosgraph_msgs/msg/Clock", "plant", PER_STEP, "all (sim time)", raw=True),
    Topic(EXO_JOINT_STATES, "sensor_msgs/msg/JointState", "plant", PER_STEP, "inner loop",
          raw=True),
    Topic(PATIENT_JOINT_STATES, "sensor_msgs/msg/JointState", "plant", PER_STEP,
          "outer loop, inner loop", raw=True),
    Topic(INTERACTION, "ulpes_msgs/msg/Interaction", "plant", PER_STEP, "outer loop",
          raw=True),
    Topic(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "plant", PERIODIC, "run_sim, tools",
          rate_text="once per sim second (`diagnostics.period`)"),
    Topic(ROBOT_DESCRIPTION, "std_msgs/msg/String", "plant", ONCE, "viewers", depth=1,
          visual=True),
    Topic(TF_STATIC, "tf2_msgs/msg/TFMessage", "plant", ONCE, "viewers", depth=1, visual=True),
    Topic(TF, "tf2_msgs/msg/TFMessage", "plant", VISUAL, "viewers", depth=100, visual=True),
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


def published_topics(nodes, visualization: bool = True) -> tuple[Topic, ...]:
    """The table's topics that ``nodes`` publish (the visual ones only with ``visualization``)."""
    nodes = set(nodes)
    return tuple(t for t in PUBLISHED if t.publisher in nodes and (visualization or not t.visual))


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

    With local taps on (:func:`enable_local_taps`: the one-process graph) the publisher of a
    ``raw`` topic also hands every payload it publishes to the process's taps."""
    spec = TOPICS.get(topic)
    if spec is None:
        raise KeyError(f"{topic} is not in ulpes_common.topics.PUBLISHED: add it there (name, "
                       "type, publisher, rate) so that the recorder's ready gate, the start-up "
                       "gates and the README's graph table know it")
    publisher = create_graph_publisher(node, msg_type, topic, spec.qos())
    if _local is None or not spec.raw:
        return publisher
    _local.publishers.setdefault(topic, []).append((node.get_name(), node.get_namespace()))
    return TappedPublisher(publisher, _local.taps.setdefault(topic, []))


class TappedPublisher:
    """A raw topic's publisher that also gives each payload to local listeners (the recorder
    hosted in the same process takes the bytes at the source: no DDS reader, no delivery, no
    take per message). Publishes CDR bytes only; anything else of rclpy's Publisher is the
    wrapped one's."""

    __slots__ = ("_publisher", "_taps", "publish")

    def __init__(self, publisher, taps: list):
        self._publisher, self._taps = publisher, taps
        send = publisher.publish

        def publish(data: bytes) -> None:
            if type(data) is not bytes:
                raise TypeError(f"{publisher.topic_name} is a raw topic: publish its CDR bytes "
                                "(ulpes_common.cdr_messages), not a message object")
            send(data)
            for tap in taps:
                tap(data)

        self.publish = publish

    def __getattr__(self, name):
        return getattr(self._publisher, name)


class _LocalTaps:
    def __init__(self):
        self.taps: dict[str, list] = {}        # topic -> callbacks(bytes)
        self.publishers: dict[str, list] = {}  # topic -> [(node name, namespace)] tapped here


_local: _LocalTaps | None = None


def enable_local_taps() -> None:
    """Turn local taps on for this process (before its nodes create their publishers)."""
    global _local
    if _local is None:
        _local = _LocalTaps()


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


def local_publishers(topic: str) -> list:
    """(node name, namespace) of this process's tapped publishers of ``topic``."""
    return list(_local.publishers.get(topic, ())) if _local is not None else []


def create_graph_subscription(node, msg_type, topic: str, callback, qos=None, raw: bool = False):
    """``node.create_subscription`` for a graph topic (QoS default :func:`subscription_qos`),
    without the default QoS-event handlers (see :func:`create_graph_publisher`)."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return node.create_subscription(
        msg_type, topic, callback, subscription_qos() if qos is None else qos,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False), raw=raw)


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (the lock-step key; exact, no floats)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns: int, stamp) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
