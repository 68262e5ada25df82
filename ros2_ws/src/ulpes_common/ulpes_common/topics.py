"""Topic names and QoS of the ULPES-Sim graph (a contract that tools and tests rely on).

No rclpy import at module level beyond the QoS helper, so the names can be used by ROS-free tools.
"""
from __future__ import annotations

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

#: Every topic of the graph with its type (what the recorder subscribes to from the start).
GRAPH_TOPICS = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    EXO_JOINT_STATES: "sensor_msgs/msg/JointState",
    PATIENT_JOINT_STATES: "sensor_msgs/msg/JointState",
    INTERACTION: "ulpes_msgs/msg/Interaction",
    TORQUE_COMMAND: "ulpes_msgs/msg/JointTorqueCommand",
    ASSIST_REFERENCE: "ulpes_msgs/msg/AssistReference",
    CYCLE_REPORT: "ulpes_msgs/msg/CycleReport",
    INNER_STATE: "ulpes_msgs/msg/InnerLoopState",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    ROSOUT: "rcl_interfaces/msg/Log",
}

#: Display-only topics (plant: description, frames, markers; outer loop: the path). The recorder
#: subscribes to them from the start but does not wait for them (they are off with
#: ``visualization.rate`` = 0).
VISUALIZATION_TOPICS = {
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    VISUALIZATION_MARKERS: "visualization_msgs/msg/MarkerArray",
    PATH_MARKERS: "visualization_msgs/msg/MarkerArray",
}

#: Depth of the graph's publishers' history. Reliable + transient-local with this depth means a
#: subscriber that matches a little late (discovery is asynchronous) still receives every
#: lock-step message, so no step is lost at start-up; ~1 s of sim time at 1 kHz.
GRAPH_HISTORY_DEPTH = 1000


def graph_qos(depth: int = GRAPH_HISTORY_DEPTH):
    """QoS of every per-step *publisher*: reliable, transient-local, keep-last ``depth``.

    Transient-local costs nothing on the per-step path and lets a transient-local reader that
    joins late (the recorder, a tool) still get the last ``depth`` messages; it is compatible
    with readers of any durability."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def subscription_qos(depth: int = GRAPH_HISTORY_DEPTH):
    """QoS of every per-step *subscription*: reliable, **volatile**, keep-last ``depth``.

    A volatile reader matches volatile and transient-local writers alike, so a client written
    like the rclpy tutorials (``create_publisher(T, topic, 10)``: reliable, volatile) is heard;
    a transient-local reader would not match it. Volatile readers get only what is published
    after the match, so the graph's nodes publish a topic's first message only once their
    writer matched every reader of it (see ``unmatched_readers``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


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
