"""The one-process graph: several of the graph's nodes in one process, on one executor.

What a ROS 2 component container does, for rclpy (which has none): the same node classes as the
per-node graph (``PlantNode``, ``OuterLoopNode``, ``InnerLoopNode``, optionally ``Recorder``),
the same topics, QoS and parameters, created in one context and spun by one executor. rclpy has
no intra-process transport, so the host gives its nodes one (``ulpes_common.topics.
enable_local_delivery``): a per-step message from a hosted publisher to a hosted reader goes
through an in-process queue, in publication order, while the same bytes still go out over DDS to
every reader outside the process (a user's node, Foxglove, ``ros2 bag record``). No step waits
for the operating system to wake another process, or for DDS. A per-step topic that only hosted
nodes of the run read (``topics.contained_topics``) goes to DDS while an outside reader is
matched, not before: such a reader gets every step from its match on, and a transient-local one
no replay of the steps published while nobody outside listened.

    python -m ulpes_bringup.composition [--nodes outer_loop,inner_loop,plant] [--unrecorded]
                                        [--ros-args --params-file params.yaml]

run_sim starts it for ``--composition one-process``. Guarantees, as in the per-node graph:

* the run ends when the plant's duration is reached; the controllers then get a short wall-time
  window to answer the plant's final state (the per-node graph's stop order does the same);
* SIGINT/SIGTERM stop the plant's stepping, let the others answer what is in flight, close a
  hosted recorder's bag and exit 0;
* a hosted recorder that cannot write (a full disk) ends the run at once: the plant stops
  stepping, the host exits 1 and the recorder's outcome names the cause;
* a callback that raises ends the run: the host logs ``node '<name>' failed: <error>`` (the
  node found from the traceback), stops the other nodes cleanly and exits with status 1;
* a bad parameter stops the host at start with the node's own message, exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
import traceback

#: node name -> "module:class" of the node classes the host can create (also the start order).
NODE_CLASSES = {
    "recorder": "ulpes_record.recorder_node:Recorder",
    "outer_loop": "ulpes_control.outer_loop_node:OuterLoopNode",
    "inner_loop": "ulpes_control.inner_loop_node:InnerLoopNode",
    "plant": "ulpes_sim.plant_node:PlantNode",
}
DEFAULT_NODES = ("outer_loop", "inner_loop", "plant")

#: Wall time the other nodes get to answer the plant's last state once it has finished.
FINAL_ANSWER_WINDOW = 0.3
#: Wall time one drain of the in-process queue may take before the executor runs the rest.
DRAIN_BUDGET = 0.002
EXIT_NODE_FAILED = 1
#: What the host logs when a node raised (it also reports the outcome under the node's name,
#: ulpes_common.outcome, which is what run_sim reads).
FAILURE_MARK = "failed:"


def node_class(name: str):
    module, cls = NODE_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)


def failing_node(tb, nodes: dict) -> str | None:
    """Name of the hosted node whose method is on the traceback ``tb`` (innermost wins)."""
    by_id = {id(n): name for name, n in nodes.items()}
    found = None
    while tb is not None:
        owner = tb.tb_frame.f_locals.get("self")
        if owner is not None and id(owner) in by_id:
            found = by_id[id(owner)]
        tb = tb.tb_next
    return found


class Host:
    """Creates the nodes in one context, spins them on one executor, shuts them down in order."""

    def __init__(self, names, args=None, unrecorded: bool = False):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from ulpes_common import node_runtime

        self._rclpy, self._runtime = rclpy, node_runtime
        self.names = [n for n in NODE_CLASSES if n in names]
        self.unrecorded = unrecorded
        # Our own signal handling (as the recorder's): rclpy's would shut the context down at
        # once, before the controllers answered the last state and the bag was closed.
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        self.logger = rclpy.logging.get_logger("graph")
        self.nodes: dict = {}
        self.exit_code = 0
        self._finished = False   # a node asked to end the run (request_shutdown)
        self._stop_signal = None
        from rclpy.task import Future
        self._done = Future()
        node_runtime.set_shutdown_handler(self._on_request_shutdown)

    def _on_request_shutdown(self, node, code: int) -> None:
        self._finished = True
        if not self._done.done():
            self._done.set_result(code)
        if code and not self.exit_code:
            self.exit_code = code

    def _on_signal(self, signum, _frame) -> None:
        if self._stop_signal is not None:  # a second signal: stop waiting for anything
            raise KeyboardInterrupt
        self._stop_signal = signum
        if not self._done.done():
            self._done.set_result(signum)

    def create(self) -> None:
        # The raw topics the hosted nodes publish reach the hosted readers in-process (topics.
        # enable_local_delivery), and a hosted recorder takes them at their publishers (topics.
        # add_local_tap): no DDS reader, take or dispatch per message inside the process. DDS
        # still carries every message to readers outside it (on the per-step topics that only
        # hosted nodes read, once such a reader is matched: topics.contained_topics).
        from ulpes_common import topics
        topics.enable_local_delivery(self.names, recorder_elsewhere=not self.unrecorded)
        for name in self.names:
            try:
                self.nodes[name] = node_class(name)()
            except SystemExit:  # a bad parameter: the node logged it, naming itself
                raise
            except Exception as exc:
                from ulpes_common.outcome import report

                self.logger.fatal(f"node '{name}' {FAILURE_MARK} could not be created: "
                                  f"{type(exc).__name__}: {exc}")
                report(name, EXIT_NODE_FAILED, f"could not be created: {type(exc).__name__}: {exc}")
                raise SystemExit(EXIT_NODE_FAILED) from None

    def share_time_source(self) -> None:
        """One sim-time source for the process: the hosted plant's /clock publications set the
        ROS clock of every hosted node on sim time, in place of rclpy's TimeSource and typed
        /clock reader per node (node_runtime.detach_time_sources). The plant still publishes
        /clock for everyone outside; without a hosted plant each node gets what it would get
        in a process of its own (``node_runtime.attach_sim_clock``)."""
        plant = self.nodes.get("plant")
        if plant is None:
            for node in self.nodes.values():
                self._runtime.attach_sim_clock(node)
            return
        set_sim_time = self._runtime.detach_time_sources(self.nodes.values())
        if set_sim_time is not None:
            plant.clock_listeners.append(set_sim_time)
            self.logger.info("one sim-time source for the hosted nodes: the plant")

    def deliver_locally(self) -> None:
        """The executor drains the in-process queue (topics.drain_local) when woken: a step's
        messages are delivered in order, in one callback, for at most DRAIN_BUDGET wall seconds
        at a time, so timers and DDS traffic still run between steps. The wake is a zero-period
        steady timer, reset when the queue stops being empty (rclpy 7.1.6's EventsExecutor
        refuses guard conditions: "Guard conditions not supported")."""
        from rclpy.clock import Clock, ClockType

        from ulpes_common import topics

        if not topics.local_delivery_topics():
            return

        def on_wake() -> None:
            wake.cancel()
            topics.drain_local(DRAIN_BUDGET)

        node = next(iter(self.nodes.values()))
        wake = node.create_timer(0.0, on_wake, clock=Clock(clock_type=ClockType.STEADY_TIME))
        wake.cancel()
        topics.set_local_wake(wake.reset)

    def run(self) -> int:
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.create()
            self.share_time_source()
            self.deliver_locally()
            from ulpes_common.node_runtime import make_executor

            plant = self.nodes.get("plant")
            executor = make_executor(getattr(plant, "executor_kind", "events"))
            for node in self.nodes.values():
                executor.add_node(node)
            self._spin(executor)
            self._stop(executor)
        except SystemExit as exc:
            self.exit_code = exc.code if isinstance(exc.code, int) else EXIT_NODE_FAILED
        except KeyboardInterrupt:
            pass
        finally:
            self._close()
            for s, h in old.items():
                signal.signal(s, h)
        return self.exit_code

    def _spin(self, executor) -> None:
        # Not executor.spin(): rclpy 7.1.6's EventsExecutor.spin() never ran the plant's first
        # (steady-clock) timer here, with or without the default QoS-event handlers. With a
        # timeout it returns at least every 0.1 s, so a signal or the run's end is seen.
        while not self._finished and self._stop_signal is None:
            try:
                executor.spin_until_future_complete(self._done, timeout_sec=0.1)
            except Exception as exc:
                self._fail(exc)
                return

    def _fail(self, exc: BaseException) -> None:
        from ulpes_common.outcome import report

        name = failing_node(exc.__traceback__, self.nodes) or "graph"
        self.logger.fatal(f"node '{name}' {FAILURE_MARK} {type(exc).__name__}: {exc}\n"
                          + "".join(traceback.format_exception(exc)).rstrip())
        report(name, EXIT_NODE_FAILED, f"raised {type(exc).__name__}: {exc}")
        self.exit_code = EXIT_NODE_FAILED
        self._finished = True

    def _stop(self, executor) -> None:
        """End of the run: no new steps, the others answer what is in flight, bag closed."""
        plant = self.nodes.get("plant")
        if plant is not None:  # also when another node ended the run (a recorder that failed)
            plant.halt()
            if self._stop_signal is not None:
                self.logger.info("stop requested: plant halted")
        deadline = time.monotonic() + FINAL_ANSWER_WINDOW
        while time.monotonic() < deadline:
            try:
                executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
            except Exception as exc:  # failing while answering the last state: still report it
                self._fail(exc)
                break
        # Everything published reached the recorder before the writers go. Hosted, it cannot lag
        # (its takes share the executor); a recorder elsewhere may, and acks arrive at Fast
        # DDS's heartbeat period (up to ~3 s), hence the wait only for remote subscribers.
        t_ack = time.monotonic()
        self._runtime.wait_for_acks([n for name, n in self.nodes.items() if name != "recorder"],
                                    timeout=5.0)
        if time.monotonic() - t_ack > 0.5:
            self.logger.info(f"waited {time.monotonic() - t_ack:.1f} s for subscribers' acks")
        recorder = self.nodes.get("recorder")
        if recorder is not None:
            from ulpes_record.recorder_node import _spin_until_quiet
            try:
                _spin_until_quiet(executor, recorder)
            except Exception as exc:
                self._fail(exc)

    def _close(self) -> None:
        recorder = self.nodes.get("recorder")
        if recorder is not None:
            recorder.finish()
        for node in reversed(list(self.nodes.values())):
            on_exit = getattr(node, "on_shutdown", None)
            if on_exit is not None:
                try:
                    on_exit()
                except Exception as exc:
                    self.logger.error(f"{node.get_name()}: on_shutdown: {exc}")
            try:
                node.destroy_node()
            except Exception:
                pass
        self._runtime.set_shutdown_handler(None)
        self._rclpy.try_shutdown()


def main(argv=None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    ap = argparse.ArgumentParser(prog="ulpes_bringup.composition",
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument("--nodes", default=",".join(DEFAULT_NODES),
                    help="comma-separated nodes to host, of: " + ", ".join(NODE_CLASSES))
    ap.add_argument("--unrecorded", action="store_true",
                    help="the run has no recorder (run_sim --no-record): without it, a run "
                         "whose recorder is not hosted here is taken to record elsewhere")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.nodes.split(",") if n.strip()]
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown or not names:
        ap.error(f"unknown node(s) {unknown}; known: {', '.join(NODE_CLASSES)}")
    code = Host(names, [sys.argv[0]] + ros_args, unrecorded=args.unrecorded).run()
    from ulpes_bringup.processes import exit_process

    exit_process(code)  # the bag is closed, rclpy shut down: no teardown of the modules


if __name__ == "__main__":
    main()
