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

from ulpes_common.paramspec import ParamSpec

#: The ``executor`` parameter every node declares (one spec, shared).
EXECUTOR_PARAM = ParamSpec(
    "executor", "events", "rclpy executor of the node's process: events (rclpy's "
    "EventsExecutor, ~3x less latency per message here) or single (SingleThreadedExecutor); in "
    "the one-process graph the plant's value is the host's executor", choices=("events", "single"))

#: Wall seconds a node's process waits, at its end, for its readers to acknowledge everything it
#: published (with env/fastdds.xml's 50 ms heartbeats this takes ~0.1 s; a reader that hangs
#: cannot hold the end up longer).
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
        kind = executor_kind or getattr(node, "executor_kind", "events")
        executor = make_executor(kind)
        executor.add_node(node)
        try:
            # spin_once in a loop, not spin(): rclpy 7.1.6's EventsExecutor.spin() stalls here
            # (lock-step plant after two steps; in the one-process graph the plant's first
            # steady-clock timer never ran). Not the QoS-event handlers: it stalls as before
            # with them removed (topics.create_graph_*), so this loop stays.
            while node.context.ok() and stop["signal"] is None:
                executor.spin_once(timeout_sec=0.1)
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
