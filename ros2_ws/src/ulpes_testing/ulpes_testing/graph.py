"""A live graph for an active test (the ``ulpes_graph`` fixture): only the nodes a test names,
on a reserved ROS domain, with the environment for the test's own node, waits on conditions and,
when it stops, the same :class:`~ulpes_testing.runs.Run` as a finished run_sim.

The parameters are run_sim's, made by the same code: ``ulpes_bringup.run.build_scenario``
(:func:`ulpes_bringup.scenario.effective_scenario` of the scenario, ``--params``, ``--set``) and
``ulpes_bringup.run.apply_run_settings`` for the nodes that run; each node is started with
``ulpes_bringup.nodes.node_command`` (what ``scripts/start_node.py NODE --params-file
RUN/params.yaml`` runs), in its own process group, dying with the test process.
"""
from __future__ import annotations

import itertools
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from .runs import GraphError, Run, _tail, default_timeout, exit_code_of, repo_root, run_sim_argv

#: Topics a user's controller publishes when the plant runs without the inner loop.
USER_CONTROLLER_TOPICS = ("/ulpes/exo/torque_command",)


class _Observer:
    """An rclpy context on the graph's domain in the test process: the clock the waits read,
    subscriptions of :meth:`Graph.wait_for_topic`, and the test's own in-process nodes, spun by
    one executor in a background thread."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        self.context = Context()
        saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                "ROS_STATIC_PEERS")}
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # read by rcl at init
        os.environ.pop("ROS_STATIC_PEERS", None)
        try:
            rclpy.init(context=self.context, domain_id=domain,
                       signal_handler_options=SignalHandlerOptions.NO)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.node = rclpy.create_node("ulpes_testing_observer", context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock_ns = -1
        self.topics: dict[str, list] = {}   # topic -> [subscription, count, last message]
        self.user_nodes: list = []
        self.error: BaseException | None = None
        self.node.create_subscription(Clock, "/clock", self._on_clock, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="ulpes_graph executor",
                                        daemon=True)
        self._thread.start()

    def _on_clock(self, msg) -> None:
        ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        if ns > self.clock_ns:
            self.clock_ns = ns

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # a callback of the test's own node raised
                if self.error is None:
                    self.error = exc
                if not self.context.ok():
                    return

    def subscribe(self, topic: str) -> list | None:
        """Subscribe to ``topic`` once it has a publisher, with a QoS that matches every
        publisher (transient-local only if all are: a late reader still gets their history)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from ulpes_record.recorder_node import message_class

        if topic in self.topics:
            return self.topics[topic]
        infos = self.node.get_publishers_info_by_topic(topic)
        if not infos:
            return None
        durable = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for i in infos)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
                         else DurabilityPolicy.VOLATILE)
        entry: list = [None, 0, None]

        def on_message(msg):
            entry[1] += 1
            entry[2] = msg

        entry[0] = self.node.create_subscription(message_class(infos[0].topic_type), topic,
                                                 on_message, qos)
        self.topics[topic] = entry
        return entry

    def add_node(self, node) -> None:
        self.user_nodes.append(node)
        self.executor.add_node(node)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for node in self.user_nodes:
            try:
                self.executor.remove_node(node)
                node.destroy_node()
            except Exception:  # already destroyed by its owner
                pass
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


class Graph:
    """Some of the graph's nodes, live (see the module docstring and ``doc/testing.md``).

    Use it as a context manager: entering starts the nodes, leaving stops every process (the
    plant first, the recorder last, your own processes after it) and makes :attr:`run`."""

    def __init__(self, folder: Path, nodes=("plant", "recorder"), scenario=None, law=None,
                 duration=None, seed=None, params=(), sets=(), *, wait_for=None,
                 ros_args=None, composition: str = "per-node", domain_range=None,
                 domain_wait: float = 300.0):
        from ulpes_bringup.nodes import COMPOSITIONS, NODES

        unknown = [n for n in nodes if n not in NODES]
        if unknown:
            raise ValueError(f"unknown node(s) {unknown}: the graph's nodes are {list(NODES)}")
        if composition not in COMPOSITIONS:
            raise ValueError(f"composition {composition!r}: one of {COMPOSITIONS}")
        self.folder = Path(folder).resolve()
        self.nodes = [n for n in NODES if n in nodes]
        self.composition = composition
        self._hosted: list[str] = []  # the nodes of the one-process graph's process
        if wait_for is None:
            wait_for = (USER_CONTROLLER_TOPICS if "plant" in self.nodes
                        and "inner_loop" not in self.nodes else ())
        self.wait_for = list(wait_for)
        self._options = dict(scenario=scenario, law=law, duration=duration, seed=seed,
                             params=params, sets=sets)
        self.ros_args = dict(ros_args or {})
        self._domain_range, self._domain_wait = domain_range, domain_wait
        self.processes: dict[str, Any] = {}   # name -> ulpes_bringup.processes.NodeProcess
        self._own: set[str] = set()           # the test's processes (start_process)
        self._reported: set[str] = set()
        self._failure: tuple[str, str] | None = None
        self._observer: _Observer | None = None
        self._reservation = None
        self._run: Run | None = None
        self._started = False
        self.scenario = None
        self.env: dict[str, str] = {}

    # --- start --------------------------------------------------------------------------------
    def start(self) -> Graph:
        """Write params.yaml, reserve a domain, start the nodes (idempotent)."""
        if self._started:
            return self
        from ulpes_bringup import domains
        from ulpes_bringup.nodes import node_command
        from ulpes_bringup.processes import NodeProcess
        from ulpes_bringup.run import (
            apply_run_settings,
            build_scenario,
            graph_environment,
            parse_args,
        )

        from .runs import write_params_files

        repo = repo_root()
        (self.folder / "logs").mkdir(parents=True, exist_ok=True)
        o = self._options
        argv = run_sim_argv(repo, self.folder, scenario=o["scenario"], law=o["law"],
                            duration=o["duration"], seed=o["seed"],
                            params_files=write_params_files(o["params"], self.folder.parent,
                                                      self.folder.name),
                            sets=o["sets"], record="recorder" in self.nodes)
        args = parse_args(argv[2:])
        self.scenario = build_scenario(args, repo)  # ScenarioError: every problem, with where
        apply_run_settings(self.scenario.values, args, self.folder, self.scenario.name,
                           nodes=self.nodes, wait_for=self.wait_for)
        self.params_file = self.scenario.write(self.folder / "params.yaml")
        self._reservation = domains.reserve_domain(domains.parse_range(self._domain_range),
                                                   wait=self._domain_wait)
        self.domain = self._reservation.domain
        self.env = graph_environment(os.environ, self.domain, self.folder)
        self._t0 = time.monotonic()
        self._started = True
        try:
            for name, argv in self._plan(node_command):
                self.processes[name] = NodeProcess(name, argv, self.env, self.folder / "logs")
        except BaseException:
            self.stop(raise_failure=False)
            raise
        return self

    def _plan(self, node_command) -> list[tuple[str, list[str]]]:
        """[(process name, argv)]: a process per node, or (one-process) the graph's nodes in
        one process (``ulpes_bringup.composition``; the recorder too, as run_sim hosts it)."""
        from ulpes_bringup.nodes import GRAPH_NODES, GRAPH_PROCESS, graph_command, qualify_overrides

        if self.composition == "per-node":
            return [(n, node_command(n, self.params_file, self.ros_args.get(n, ())))
                    for n in self.nodes]
        self._hosted = [n for n in self.nodes if n in GRAPH_NODES or n == "recorder"]
        extra = [a for n in self._hosted for a in qualify_overrides(
            n, [x for x in self.ros_args.get(n, ()) if x != "--ros-args"])]
        return [(GRAPH_PROCESS, graph_command(self._hosted, self.params_file, extra))]

    def _process_of(self, node: str) -> str:
        """The process that runs ``node`` (one-process: the graph's)."""
        from ulpes_bringup.nodes import GRAPH_PROCESS

        return GRAPH_PROCESS if node in self._hosted else node

    def _log_of(self, name: str) -> str:
        """The log of node or process ``name`` so far (a hosted node: its tagged lines)."""
        from .runs import split_tagged_log

        proc = self.processes[self._process_of(name)]
        try:
            text = proc.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return split_tagged_log(text).get(name, "") if name in self._hosted else text

    def __enter__(self) -> Graph:
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop(raise_failure=exc_type is None)

    # --- the test's own nodes -----------------------------------------------------------------
    def start_process(self, argv, name: str | None = None, env: dict | None = None,
                      cwd=None):
        """Start one of your own processes (e.g. your controller node) on the graph's domain:
        its own process group, output to ``logs/<name>.log``, stopped when the graph stops,
        and if it dies with a non-zero status the test fails naming it. ``env`` is added to
        :attr:`env`. Returns its ``ulpes_bringup.processes.NodeProcess`` (``.proc``: Popen)."""
        from ulpes_bringup.processes import NodeProcess

        self.start()
        argv = [str(a) for a in argv]
        if name is None:
            script = argv[1] if len(argv) > 1 and Path(argv[0]).name.startswith("python") \
                else argv[0]
            name = Path(script).stem
        if name in self.processes:
            raise ValueError(f"a process named {name!r} is already running in this graph")
        self.processes[name] = NodeProcess(name, argv, {**self.env, **(env or {})},
                                           self.folder / "logs", cwd=cwd)
        self._own.add(name)
        return self.processes[name]

    @property
    def context(self):
        """An rclpy ``Context`` on the graph's domain for a node in the test process:
        ``node = MyController(context=g.context); g.add_node(node)``."""
        return self._observe().context

    def add_node(self, node) -> None:
        """Spin your in-process rclpy node (created with :attr:`context`) with the graph, in a
        background thread, until the graph stops; an exception in its callbacks fails the
        next wait."""
        self._observe().add_node(node)

    def _observe(self) -> _Observer:
        self.start()
        if self._observer is None:
            self._observer = _Observer(self.domain)
        return self._observer

    # --- waiting ------------------------------------------------------------------------------
    def _dead(self) -> tuple[str, int] | None:
        """A process that ended when it should not have (not yet reported): any non-zero exit,
        a graph node's exit 0 (the plant's end and divergence are the run's end)."""
        from ulpes_common.outcome import EXIT_DIVERGED

        for name, p in self.processes.items():
            code = p.poll()
            if code is None or name in self._reported:
                continue
            if name == self._process_of("plant") and code in (0, EXIT_DIVERGED):
                continue
            if code == 0 and name in self._own:
                continue
            return name, code
        return None

    def _death_message(self, name: str) -> str:
        from ulpes_bringup.run import process_outcome

        proc = self.processes[name]
        node, _, reason = process_outcome(name, proc, self.folder / "logs")
        self._failure = self._failure or (node, reason)
        proc.finish_reading()
        kind = "your process" if name in self._own else "node"
        return (f"{kind} '{node}' died: {reason}. Its last log lines ({proc.log_path}):\n    "
                + _tail("\n".join(proc.tail)))

    def check(self) -> None:
        """Fail now if a process died or an in-process node raised."""
        dead = self._dead()
        if dead is not None:
            self._reported.add(dead[0])
            raise GraphError(self._death_message(dead[0]))
        if self._observer is not None and self._observer.error is not None:
            err, self._observer.error = self._observer.error, None
            raise GraphError(f"an in-process node raised in its callback: "
                             f"{type(err).__name__}: {err}") from err

    def _plant_ended(self) -> str | None:
        """Why the plant stopped ("duration reached", "diverged: ...") or None while it runs."""
        plant = self.processes.get(self._process_of("plant"))
        if plant is None or plant.poll() is None:
            return None
        line = next((ln for ln in reversed(plant.tail) if "run finished" in ln), "")
        return line.split("run finished ", 1)[-1] if line else f"exit status {plant.poll()}"

    def _wait(self, what: str, cond, timeout: float, ended_ok: bool = False):
        deadline = time.monotonic() + timeout
        while True:
            found = cond()
            if found is not None and found is not False:
                return found
            self.check()
            ended = self._plant_ended()
            if ended is not None and not ended_ok:
                found = cond()
                if found is not None and found is not False:
                    return found
                raise GraphError(f"the run ended before {what}: the plant stopped "
                                 f"({ended})")
            if time.monotonic() > deadline:
                raise GraphError(f"no {what} within {timeout:g} s (graph in {self.folder}); "
                                 + self._where())
            time.sleep(0.02)

    def _where(self) -> str:
        if "plant" not in self.nodes:
            return "(no plant in this graph)"
        lines = "\n    ".join(self._log_of("plant").rstrip().splitlines()[-25:])
        return f"the plant's last log lines:\n    {lines}"

    @property
    def dt(self) -> float:
        self.start()
        return float(self.scenario.values["plant"]["physics.dt"])

    @property
    def steps(self) -> int | None:
        """The plant's last step (duration / dt), None for a run without end."""
        duration = float(self.scenario.values["plant"].get("duration") or 0.0)
        return int(round(duration / self.dt)) if duration > 0 else None

    def wait_for_step(self, k: int, timeout: float = 60.0) -> int:
        """Wait until the plant has published the state of step ``k`` (sim time k·Δ on
        /clock); returns the last step seen."""
        if "plant" not in self.nodes:
            raise GraphError("wait_for_step needs the plant among the graph's nodes")
        observer = self._observe()
        target = int(round(k * self.dt * 1e9))
        dt_ns = int(round(self.dt * 1e9))

        def reached():
            if observer.clock_ns >= target:
                return observer.clock_ns // dt_ns
            if self.processes[self._process_of("plant")].poll() == 0 \
                    and self.steps is not None \
                    and k <= self.steps:  # it finished: every step was published
                return self.steps
            return None
        return self._wait(f"step {k} (t = {k * self.dt:g} s)", reached, timeout)

    def wait_for_topic(self, topic: str, timeout: float = 30.0, count: int = 1):
        """Wait until ``count`` messages of ``topic`` have arrived (counted from when the wait
        first saw a publisher; a transient-local topic's history counts); returns the last."""
        observer = self._observe()

        def arrived():
            entry = observer.subscribe(topic)
            return entry[2] if entry is not None and entry[1] >= count else None
        return self._wait(f"{count} message(s) on {topic}", arrived, timeout, ended_ok=True)

    def wait_for_log(self, name: str, text: str, timeout: float = 30.0) -> str:
        """Wait for a line containing ``text`` in the log of node or process ``name``."""
        self.start()
        if name not in self.processes and name not in self._hosted:
            raise GraphError(f"no node or process {name!r} in this graph "
                             f"({self.nodes + sorted(self._own)})")

        def line():
            return next((ln for ln in self._log_of(name).splitlines() if text in ln), None)
        return self._wait(f"{text!r} in the log of {name}", line, timeout, ended_ok=True)

    def wait_for_end(self, timeout: float | None = None) -> str:
        """Wait until the plant has ended the run (its duration reached, or diverged); returns
        why it stopped. Default timeout: 10 × duration + 120 s."""
        if "plant" not in self.nodes:
            raise GraphError("a graph without the plant has no end: leave the with block to "
                             "stop it")
        if self.steps is None:
            raise GraphError("the plant's duration is 0 (no end): leave the with block to stop")
        timeout = default_timeout(self.steps * self.dt) if timeout is None else timeout
        return self._wait("end of the run", self._plant_ended, timeout, ended_ok=True)

    # --- stop ---------------------------------------------------------------------------------
    def stop(self, raise_failure: bool = True) -> Run:
        """Stop every process and make :attr:`run` (also what leaving the with block does). A
        process that had died and was not reported yet fails the test here."""
        if self._run is not None:
            return self._run
        from ulpes_bringup.processes import stop_all
        from ulpes_bringup.run import finish_summary, run_status
        from ulpes_common.outcome import EXIT_DIVERGED

        dead = self._dead()
        message = self._death_message(dead[0]) if dead is not None else None
        plant = self.processes.get(self._process_of("plant")) if "plant" in self.nodes else None
        plant_code = plant.poll() if plant is not None else None
        try:
            stop_all(self.processes)
        finally:
            if self._observer is not None:
                self._observer.close()
                self._observer = None
            if self._reservation is not None:
                self._reservation.release()
        diverged = None
        if plant_code == EXIT_DIVERGED:
            diverged = self._plant_ended() or "diverged"
        status = run_status(self._failure, diverged,
                            plant_code is None and self._failure is None)
        wall = round(time.monotonic() - getattr(self, "_t0", time.monotonic()), 2)
        if self.scenario is not None:
            summary = {"scenario": self.scenario.name,
                       "law": (self.scenario.values.get("inner_loop", {}).get("law")
                               if "inner_loop" in self.nodes else None),
                       "run_folder": str(self.folder), "composition": self.composition,
                       "nodes": self.nodes, "processes": sorted(self._own), "status": status,
                       "wall_time": wall, "domain": getattr(self, "domain", None)}
            if diverged:
                summary["diverged"] = diverged
            finish_summary(summary, self.folder, plots=False)
        self._run = Run(self.folder, exit_code_of(status), wall_time=wall,
                        domain=getattr(self, "domain", None))
        if message is not None and raise_failure:
            raise GraphError(message)
        return self._run

    @property
    def run(self) -> Run:
        """The :class:`Run` of the stopped graph."""
        if self._run is None:
            raise GraphError("the graph is still running: use g.run after the with block "
                             "(or call g.stop())")
        return self._run


class GraphFactory:
    """The ``ulpes_graph`` fixture: ``with ulpes_graph(nodes=[...], duration=...) as g:``."""

    def __init__(self, base: Path):
        self.base = Path(base)
        self._count = itertools.count(1)
        self.graphs: list[Graph] = []

    def __call__(self, nodes=("plant", "recorder"), scenario=None, law=None, duration=None,
                 seed=None, params=(), sets=(), *, wait_for=None, ros_args=None,
                 composition: str = "per-node", domain_range=None, domain_wait: float = 300.0,
                 out=None) -> Graph:
        """A graph of ``nodes`` (any of recorder, outer_loop, inner_loop, plant) with run_sim's
        parameters (``scenario``, ``law``, ``duration``, ``seed``, ``params``, ``sets``: as
        ``ulpes_run``). ``wait_for``: topics your own processes publish, which step 0 waits
        for (default: the torque command when the plant runs without the inner loop).
        ``ros_args``: {node: ["-p", "name:=value", ...]} added to a node's command line (wins
        over the parameter file). ``composition``: ``per-node`` (a process per node, as
        ``start_node.py`` starts them) or ``one-process`` (the nodes in one process on one
        executor, as run_sim's default; the recorder keeps step with the plant). ``out``: the
        run folder (default: under the test's ``tmp_path``)."""
        folder = Path(out) if out is not None else self.base / f"graph{next(self._count)}"
        graph = Graph(folder, nodes, scenario, law, duration, seed, params, sets,
                      wait_for=wait_for, ros_args=ros_args, composition=composition,
                      domain_range=domain_range, domain_wait=domain_wait)
        self.graphs.append(graph)
        return graph

    def close(self) -> None:
        """Stop every graph still running (fixture teardown; never leaves a process)."""
        for graph in self.graphs:
            if graph._started and graph._run is None:
                try:
                    graph.stop(raise_failure=False)
                except Exception as exc:  # keep stopping the others
                    print(f"ulpes_graph: stopping {graph.folder}: {exc}", file=sys.stderr)
