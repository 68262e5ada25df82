"""``main()`` boilerplate shared by every node: init, create, spin, clean shutdown.

Modelled on ros2/examples. SIGINT/SIGTERM end the spin; a node may also finish by itself by
calling ``request_shutdown(node, code)`` (the plant does when its run's duration is reached).
Parameter errors exit with status 2 (see ros_params).
"""
from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future

from ulpes_common.paramspec import ParamSpec

#: The ``executor`` parameter every node declares (one spec, shared).
EXECUTOR_PARAM = ParamSpec(
    "executor", "events", "rclpy executor of the node's process: events (rclpy's "
    "EventsExecutor, ~3x less latency per message here) or single (SingleThreadedExecutor); in "
    "the one-process graph the plant's value is the host's executor", choices=("events", "single"))

#: Wall seconds a node's process waits, at its end, for its readers to acknowledge everything it
#: published (with env/fastdds.xml's 50 ms heartbeats this takes ~0.1 s; a reader that hangs
#: cannot hold the end up longer). The run's recorders are not left to this bound: the
#: lock-step plant ends only once they have written its last step (``recorder_gate``), so what
#: is left to acknowledge here is the final state and what outside readers (a viewer) lag.
ACK_TIMEOUT = 5.0

_exit_code = {"value": 0}
_shutdown_handler: list = [None]


def request_shutdown(node, code: int = 0) -> None:
    """Finish the spin of ``node``'s process with ``code`` (called from a callback).

    A process that hosts several nodes (ulpes_bringup.composition) installs its own handler with
    :func:`set_shutdown_handler`: one node finishing must not end the others' spin at once."""
    if _shutdown_handler[0] is not None:
        _shutdown_handler[0](node, code)
        return
    _exit_code["value"] = code
    # Our writers go with the context: first let every reliable reader have everything (a
    # reader in another process that fell behind, e.g. a recorder on a loaded machine, is still
    # being repaired; measured: half of a 2 s run's /tf lost without this).
    wait_for_acks([node], timeout=ACK_TIMEOUT)
    node.context.try_shutdown()


def set_shutdown_handler(handler: Callable[[object, int], None] | None) -> None:
    """Route :func:`request_shutdown` to ``handler(node, code)`` (None: the default)."""
    _shutdown_handler[0] = handler


def make_executor(kind: str = "events"):
    """The executor the graph uses. ``events`` is rclpy's EventsExecutor (3-4x less latency per
    message than the SingleThreadedExecutor here: docs/environment.md); ``single`` is the
    classic one."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    return SingleThreadedExecutor()


def wait_for_acks(nodes, timeout: float = 5.0) -> None:
    """Block until every reliable subscriber (the recorder) acknowledged everything ``nodes``
    published, or ``timeout`` wall seconds: a writer destroyed earlier takes its unsent samples
    with it (a recorder that lagged behind a fast graph would lose the run's last steps)."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    for node in nodes:
        for pub in list(node.publishers):
            left = deadline - time.monotonic()
            if left <= 0:
                return
            try:
                pub.wait_for_all_acked(Duration(seconds=left))
            except Exception:  # context already shut down (Ctrl-C of a single node)
                return


def detach_time_sources(nodes) -> Callable[[int], None] | None:
    """Take rclpy's typed /clock reader away from each of ``nodes`` that is on sim time, and
    return ``set_sim_time(ns)``, which sets all their ROS clocks (None: no node on sim time).

    rclpy's TimeSource gives every node on sim time a typed /clock reader: at 1 kHz that is a
    delivery, a take and rclpy's message conversion per step and node (~33 µs here). The
    caller feeds ``set_sim_time`` from one cheaper source: the hosted plant's publications (the
    one-process graph) or one raw reader (:func:`read_clock_raw`). rclpy has no public way to
    share a TimeSource, hence its private fields; a later ``use_sim_time`` change made at run
    time would give the node its typed reader back."""
    from rclpy.clock import ClockType
    from rclpy.time import Time

    clocks = []
    for node in nodes:
        source = node._time_source
        if not source.ros_time_is_active:
            continue
        if source._clock_sub is not None:
            node.destroy_subscription(source._clock_sub)
            source._clock_sub = None
        clocks.append(node.get_clock())
    if not clocks:
        return None
    ros_time = ClockType.ROS_TIME
    time_point = type(Time(clock_type=ros_time)._time_handle)  # rclpy's rcl_time_point_t
    handles = [clock.handle for clock in clocks]

    def set_sim_time(ns: int) -> None:
        # ROSClock.set_ros_time_override(Time(...)) without the Time object and the type checks
        # (15.6 -> ~8 µs a step for four clocks); rcl still runs the clocks' jump callbacks.
        now = time_point(ns, ros_time)
        for handle in handles:
            with handle:
                handle.set_ros_time_override(now)

    return set_sim_time


def read_clock_raw(node) -> bool:
    """Give a node on sim time a raw /clock reader (``wire.clock_ns``) in place of rclpy's
    typed one, with the TimeSource's QoS (best effort, depth 1). False: not on sim time. A
    payload that is no Clock is dropped (counted in the node's ``undecodable``, if it has one)
    and leaves the clock where it was."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock as ClockMsg

    from ulpes_common import topics, wire

    set_sim_time = detach_time_sources([node])
    if set_sim_time is None:
        return False
    on_clock = wire.raw_callback(node, topics.CLOCK, wire.clock_ns, set_sim_time,
                                 getattr(node, "undecodable", None))
    topics.create_graph_subscription(
        node, ClockMsg, topics.CLOCK, on_clock,
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True, local=False)
    return True


def attach_sim_clock(node) -> str | None:
    """Give a node on sim time its clock source, the cheapest that is exact for it, and say
    which: ``"steps"`` for a node that declares ``SIM_CLOCK_FROM_STEPS`` (a lock-step
    controller: its ROS clock is set to the stamp of each step it answers, through its
    ``set_sim_time`` attribute; no /clock reader at all), ``"clock"`` for any other (a raw /clock
    reader, :func:`read_clock_raw`), None for a node not on sim time.

    Why: a /clock reader in another process than the plant costs both sides a delivery every
    step (per-node, 10 s, 3 alternated pairs: dropping the outer and inner loop's readers took
    1 324-1 397 -> 1 259-1 316 µs of CPU a step off the graph). A lock-step controller already
    reads the step's stamp, which is the plant's sim time of that step; between two answers its
    clock stays at the last one, where /clock would already say the next step."""
    if getattr(node, "SIM_CLOCK_FROM_STEPS", False):
        set_sim_time = detach_time_sources([node])
        if set_sim_time is None:
            return None
        node.set_sim_time = set_sim_time
        return "steps"
    return "clock" if read_clock_raw(node) else None


def publish_status(publisher, name: str, values: dict, stamp_ns: int, message: str = "",
                   warn: bool = False) -> None:
    """One ``diagnostic_msgs/DiagnosticArray`` with one status ``name`` (e.g. ``ulpes_control:
    inner_loop``) whose key/values are ``values`` as text, stamped ``stamp_ns``: a node's
    counters on /diagnostics (the plant builds its own, with its hardware id)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from ulpes_common import topics

    status = DiagnosticStatus(name=name, message=message,
                              level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK)
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray(status=[status])
    topics.ns_to_stamp(stamp_ns, arr.header.stamp)
    publisher.publish(arr)


def run_node(factory: Callable[[], object], executor_kind: str | None = None,
             args=None) -> int:
    """Create the node with ``factory`` inside an initialised context and spin it until done.

    SIGINT/SIGTERM end the spin (a second one: at once); then the node's ``on_shutdown`` runs
    and its readers get :data:`ACK_TIMEOUT` to acknowledge what it published, before the
    context (and the writers) go. rclpy's own handlers would shut the context down at the
    signal, dropping what a slow reader in another process had not received yet."""
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"signal": None}

    def on_signal(signum, _frame):
        if stop["signal"] is not None:
            raise KeyboardInterrupt
        stop["signal"] = signum

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = factory()
        attach_sim_clock(node)
        kind = executor_kind or getattr(node, "executor_kind", "events")
        executor = make_executor(kind)
        executor.add_node(node)
        try:
            # Not spin(): rclpy 7.1.6's EventsExecutor.spin() stalls here (lock-step plant
            # after two steps; in the one-process graph the plant's first steady-clock timer
            # never ran), with or without the QoS-event handlers. spin_until_future_complete
            # with a timeout (as the one-process host) dispatches every event in C++ and
            # returns at least every 0.1 s, so a signal or the context's end is seen; a
            # spin_once per event cost a Python round trip per message.
            never = Future()
            while node.context.ok() and stop["signal"] is None:
                executor.spin_until_future_complete(never, timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            on_exit = getattr(node, "on_shutdown", None)
            if on_exit is not None:
                on_exit()
            if stop["signal"] is not None and node.context.ok():
                try:
                    wait_for_acks([node], timeout=ACK_TIMEOUT)
                except KeyboardInterrupt:
                    pass
    except SystemExit as exc:
        _exit_code["value"] = exc.code if isinstance(exc.code, int) else 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # context already gone at Ctrl-C
                pass
        rclpy.try_shutdown()
    return _exit_code["value"]


def main_for(factory: Callable[[], object]) -> None:
    sys.exit(run_node(factory))
