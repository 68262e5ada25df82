"""Live view: the graph's topics, decimated, on a Foxglove WebSocket server (``foxglove-sdk``).

``run_sim.py --live [PORT]`` starts this node next to the graph; in the Foxglove app: *Open
connection* → *Foxglove WebSocket* → ``ws://localhost:PORT``, then load docs/foxglove/ulpes.json.

The recorder's path, minus the file: raw subscriptions (exact CDR wire bytes, no per-type code),
one Foxglove channel per topic with the type's full ``ros2msg`` schema (what the bag stores) and
``cdr`` encoding. Messages are forwarded only while a client subscribes to the channel, and at
most ``rate`` per wall second and topic (the 1 kHz per-step topics are decimated; /tf, markers and
the once-only topics pass whole). Log times are sim time (header stamp, /clock, else the latest
/clock), as in the bag, so the 3D panel's /tf stamps and the plots share one time line.

Off the lock-step path: the node never publishes, and its subscriptions are best effort (no
acknowledgements or resends asked of the graph's publishers) — except the once-only, latched
topics, which are reliable + transient-local so a late viewer still gets the robot description.
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ulpes_common import topics as graph
from ulpes_common.node_runtime import main_for
from ulpes_common.paramspec import ParameterError, ParamSpec
from ulpes_common.ros_params import declare_parameters, fail

from .bag_sink import STAMP_CLOCK, STAMP_HEADER, leading_time_ns, stamp_rule
from .bag_writer import DefinitionNotFoundError, message_definition
from .recorder_node import DEFAULT_TOPICS, message_class, parse_topic_entry

#: Published once and latched: subscribed reliable + transient-local, never decimated.
LATCHED_TOPICS = (graph.ROBOT_DESCRIPTION, graph.TF_STATIC, graph.PATH_MARKERS)

PARAMETERS = (
    ParamSpec("port", 8765, "TCP port of the Foxglove WebSocket server (0: any free port)",
              low=0, high=65535),
    ParamSpec("host", "127.0.0.1", "address the server binds (0.0.0.0: every interface)"),
    ParamSpec("rate", 30.0, "most messages forwarded per wall second and topic", "Hz",
              low=0.0, high=10000.0, low_open=True),
    ParamSpec("topics", list(DEFAULT_TOPICS), "topics to serve, each '/name:pkg/msg/Type'"),
)

_LIVE_DEPTH = 10


def _qos(latched: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=_LIVE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if latched else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class LiveView(Node):
    def __init__(self):
        super().__init__("live")
        p = declare_parameters(self, PARAMETERS)
        import foxglove

        try:
            entries = [parse_topic_entry(e) for e in p["topics"]]
        except ValueError as exc:
            fail(self, ParameterError("topics", list(p["topics"]), f"'/name:pkg/msg/Type' ({exc})"))
        # Latched topics: their last message, sent again to a client that subscribes later
        # (the server keeps no history; the replay runs on our executor, not the server's thread).
        self._latched: dict[str, tuple] = {}
        self._replay: set[str] = set()
        node = self

        class _Listener:
            def on_subscribe(self, client, channel) -> None:
                if channel.topic in LATCHED_TOPICS:
                    node._replay.add(channel.topic)

        try:
            self.server = foxglove.start_server(name="ulpes-sim", host=p["host"], port=p["port"],
                                                server_listener=_Listener())
        except Exception as exc:  # port in use, bad address
            fail(self, ParameterError("port", p["port"], f"a free port on {p['host']} ({exc})"))
        self._period = 1.0 / p["rate"]
        self._clock_ns = 0
        self.forwarded = 0
        self._subscriptions = []
        for topic, type_name in entries:
            if type_name is None:
                continue
            try:
                definition = message_definition(type_name)
                msg_class = message_class(type_name)
            except (ImportError, AttributeError, DefinitionNotFoundError) as exc:
                self.get_logger().warn(f"not serving {topic}: type {type_name} unknown ({exc})")
                continue
            channel = foxglove.Channel(
                topic, message_encoding="cdr",
                schema=foxglove.Schema(name=type_name, encoding="ros2msg",
                                       data=definition.encode()))
            latched = topic in LATCHED_TOPICS
            handler = self._handler(topic, channel, stamp_rule(type_name, definition),
                                    0.0 if latched or topic == graph.TF else self._period)
            self._subscriptions.append(self.create_subscription(
                msg_class, topic, handler, _qos(latched), raw=True))
        self.create_timer(0.2, self._replay_latched, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"Foxglove WebSocket server on ws://{p['host']}:{self.server.port}: "
            f"{len(self._subscriptions)} topics, at most {p['rate']:g} msg/s each")

    def _replay_latched(self) -> None:
        while self._replay:
            item = self._latched.get(self._replay.pop())
            if item is not None:
                channel, data, log_time = item
                channel.log(data, log_time=log_time)

    def _handler(self, topic: str, channel, rule: str, period: float):
        last = [-1e9]
        latched = topic in LATCHED_TOPICS

        def on_message(data: bytes) -> None:
            if rule == STAMP_CLOCK:
                t = leading_time_ns(data)
                if t is not None:
                    self._clock_ns = t
            now = time.monotonic()
            if latched:
                t = leading_time_ns(data) if rule in (STAMP_CLOCK, STAMP_HEADER) else None
                self._latched[topic] = (channel, data, self._clock_ns if t is None else t)
            if now - last[0] < period or not channel.has_sinks():
                return
            last[0] = now
            t = leading_time_ns(data) if rule in (STAMP_CLOCK, STAMP_HEADER) else None
            channel.log(data, log_time=self._clock_ns if t is None else t)
            self.forwarded += 1

        return on_message

    def on_shutdown(self) -> None:
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
        self.get_logger().info(f"live view stopped ({self.forwarded} messages forwarded)")


def main(args=None) -> None:
    main_for(LiveView)


if __name__ == "__main__":
    main()
