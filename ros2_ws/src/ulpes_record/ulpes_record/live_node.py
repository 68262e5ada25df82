"""Live view: the graph's topics, decimated, on a Foxglove WebSocket server (``foxglove-sdk``).

``run_sim.py --live [PORT]``; in the Foxglove app: *Open connection* → *Foxglove WebSocket* →
``ws://localhost:PORT``, then load docs/foxglove/ulpes.json.

:class:`LiveServer` is the Foxglove side: one channel per topic with the type's full ``ros2msg``
schema (what the bag stores) and ``cdr`` encoding, fed with the exact wire bytes a raw
subscription receives. A message is forwarded only while a client subscribes to its channel, and
at most ``rate`` per wall second and topic (the 1 kHz per-step topics are decimated; /tf, the
markers and the once-only topics pass whole). Log times are sim time (header stamp, /clock, else
the latest /clock), as in the bag, so the 3D panel's /tf stamps and the plots share one time
line. The once-only latched topics (/robot_description, /tf_static, the path) are kept and sent
again to a client that subscribes later.

Where it runs (off the lock-step path either way):

* in the **recorder** (recorder parameter ``live.port``), when the run is recorded: the recorder
  already takes every message as wire bytes, so the live view adds no subscriber to the graph's
  1 kHz topics — one more matched reader would cost every publish on the lock-step path;
* in this **node** (``live``) when it is not (``--no-record``): best-effort subscriptions (no
  acknowledgements or resends asked of the graph's publishers), except the latched topics.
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
from .topic_entries import DEFAULT_TOPICS, message_class, parse_topic_entry

#: Published once and latched: never decimated, replayed to late clients.
LATCHED_TOPICS = (graph.ROBOT_DESCRIPTION, graph.TF_STATIC, graph.PATH_MARKERS)
#: Low-rate topics forwarded whole (already decimated by their publisher).
UNDECIMATED_TOPICS = LATCHED_TOPICS + (graph.TF, graph.VISUALIZATION_MARKERS,
                                       graph.CYCLE_REPORT, graph.DIAGNOSTICS, graph.ROSOUT)
DEFAULT_RATE = 30.0
REPLAY_PERIOD = 0.2  # s wall between checks for late subscribers of latched topics


class LiveServer:
    """A Foxglove WebSocket server fed with CDR wire bytes (no rclpy; thread: the caller's)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, rate: float = DEFAULT_RATE):
        import foxglove

        self._foxglove = foxglove
        self._period = 1.0 / rate
        self._clock_ns = 0
        self._latched: dict[str, tuple] = {}
        self._replay: set[str] = set()
        self.forwarded = 0
        server = self

        class _Listener:  # called on the server's thread: only note it, replay on ours
            def on_subscribe(self, client, channel) -> None:
                if channel.topic in LATCHED_TOPICS:
                    server._replay.add(channel.topic)

        self.server = foxglove.start_server(name="ulpes-sim", host=host, port=port,
                                            server_listener=_Listener())

    @property
    def port(self) -> int:
        return self.server.port

    def add_topic(self, topic: str, type_name: str, definition: str):
        """A channel for ``topic``; returns the callback ``on_message(cdr_bytes)`` to feed it."""
        fg = self._foxglove
        channel = fg.Channel(topic, message_encoding="cdr",
                             schema=fg.Schema(name=type_name, encoding="ros2msg",
                                              data=definition.encode()))
        rule = stamp_rule(type_name, definition)
        stamped = rule in (STAMP_CLOCK, STAMP_HEADER)
        latched = topic in LATCHED_TOPICS
        period = 0.0 if topic in UNDECIMATED_TOPICS else self._period
        last = [-1e9]

        def on_message(data: bytes) -> None:
            if rule == STAMP_CLOCK:
                self._clock_ns = leading_time_ns(data) or self._clock_ns
            if latched:
                t = leading_time_ns(data) if stamped else None
                self._latched[topic] = (channel, data, self._clock_ns if t is None else t)
            now = time.monotonic()
            if now - last[0] < period or not channel.has_sinks():
                return
            last[0] = now
            t = leading_time_ns(data) if stamped else None
            channel.log(data, log_time=self._clock_ns if t is None else t)
            self.forwarded += 1

        return on_message

    def replay_latched(self) -> None:
        """Send the latched topics' last message again to channels a client just subscribed."""
        while self._replay:
            item = self._latched.get(self._replay.pop())
            if item is not None:
                channel, data, log_time = item
                channel.log(data, log_time=log_time)

    def stop(self) -> None:
        self.server.stop()


def live_parameters(default_port: int = -1) -> tuple[ParamSpec, ...]:
    """The live view's parameters ``live.*`` (the recorder: off by default; the live node: 8765)."""
    return (
        ParamSpec("live.port", default_port, "TCP port of the Foxglove WebSocket server (0: any "
                  "free port; -1: no live view)", low=-1, high=65535),
        ParamSpec("live.host", "127.0.0.1", "address the server binds (0.0.0.0: every "
                  "interface)"),
        ParamSpec("live.rate", DEFAULT_RATE, "most messages forwarded per wall second and "
                  "topic (the per-step topics; /tf and the markers pass whole)", "Hz",
                  low=0.0, high=10000.0, low_open=True),
    )


def start_live_server(node, p: dict):
    """A LiveServer from the node's ``live.*`` parameters, with the replay timer; stops the node
    with a parameter error if the port cannot be bound."""
    try:
        live = LiveServer(p["live.host"], p["live.port"], p["live.rate"])
    except Exception as exc:  # port in use, bad address
        fail(node, ParameterError("live.port", p["live.port"],
                                  f"a free port on {p['live.host']} ({exc})"))
    node.create_timer(REPLAY_PERIOD, live.replay_latched,
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
    node.get_logger().info(f"live view: Foxglove WebSocket server on "
                           f"ws://{p['live.host']}:{live.port}")
    return live


def _live_qos(latched: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10,
        reliability=ReliabilityPolicy.RELIABLE if latched else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class LiveView(Node):
    """The live view as its own node (runs without a recorder)."""

    def __init__(self):
        super().__init__("live")
        specs = live_parameters(8765) + (
            ParamSpec("live.topics", list(DEFAULT_TOPICS), "topics to serve, each "
                      "'/name:pkg/msg/Type'"),)
        p = declare_parameters(self, specs)
        try:
            entries = [parse_topic_entry(e) for e in p["live.topics"]]
        except ValueError as exc:
            fail(self, ParameterError("live.topics", list(p["live.topics"]),
                                      f"'/name:pkg/msg/Type' ({exc})"))
        if p["live.port"] < 0:
            fail(self, ParameterError("live.port", p["live.port"], "a port in [0, 65535]"))
        self.live = start_live_server(self, p)
        self._subscriptions = []
        for topic, type_name in entries:
            if type_name is None:
                continue
            try:
                definition, msg_class = message_definition(type_name), message_class(type_name)
            except (ImportError, AttributeError, DefinitionNotFoundError) as exc:
                self.get_logger().warn(f"not serving {topic}: type {type_name} unknown ({exc})")
                continue
            self._subscriptions.append(self.create_subscription(
                msg_class, topic, self.live.add_topic(topic, type_name, definition),
                _live_qos(topic in LATCHED_TOPICS), raw=True))

    def on_shutdown(self) -> None:
        live = getattr(self, "live", None)
        if live is not None:
            live.stop()
            self.get_logger().info(f"live view stopped ({live.forwarded} messages forwarded)")


def main(args=None) -> None:
    main_for(LiveView)


if __name__ == "__main__":
    main()
