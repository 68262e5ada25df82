"""A finished run as data (:class:`Run`), and run_sim as a test's subprocess (:class:`RunFactory`,
the ``ulpes_run`` fixture; :class:`RunningRun` for a run the test watches while it goes on).

A run folder is what ``scripts/run_sim.py`` writes (README, "The run folder"): ``params.yaml``,
``bag/``, ``logs/``, ``summary.json``. :class:`Run` reads every part of it lazily, so a test
pays only for what it asks.
"""
from __future__ import annotations

import itertools
import json
import os
import re
import signal
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ulpes_bringup.run import EXIT_STATUS

#: A log line of an rcutils logger: ``[INFO] [1797480936.95] [plant]: text``.
_LOG_TAG = re.compile(r"^\[[A-Z]+\] \[[0-9.]+\] \[([^\]]+)\]: ")
#: run_sim's exit status when it refused the parameters (nothing was started).
EXIT_REFUSED = 2


class GraphError(AssertionError):
    """A run or graph that could not do what the test asked (a node died, a wait timed out):
    fails the test with a message that names the node and shows its last log lines."""


def repo_root() -> Path:
    """The ULPES-Sim repository this package was built from (it holds ``scripts/run_sim.py``)."""
    candidates = [Path(__file__).resolve().parents]
    venv = os.environ.get("VIRTUAL_ENV")
    if venv:
        candidates.append([Path(venv).resolve().parent])
    for parents in candidates:
        for parent in parents:
            if (parent / "scripts" / "run_sim.py").is_file() and (parent / "ros2_ws").is_dir():
                return parent
    raise GraphError("cannot find the ULPES-Sim repository (scripts/run_sim.py) above "
                     f"{Path(__file__).resolve()} or $VIRTUAL_ENV; run pytest through "
                     "scripts/run_tests.py")


def processes_of(folder: str | Path) -> dict[int, str]:
    """{pid: command line} of every process on this host (but this one) whose command line
    names ``folder``: a run's nodes name its ``params.yaml``, run_sim its ``--out``."""
    needle = str(folder)
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if needle in cmd:
            found[int(d.name)] = cmd.strip()
    return found


def split_tagged_log(text: str) -> dict[str, str]:
    """The one-process graph's ``graph.log`` by node: {logger name: its lines}; a line without
    a tag (a traceback, pybullet's banner) goes with the tagged line before it."""
    out: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines(keepends=True):
        m = _LOG_TAG.match(line)
        if m:
            current = m.group(1)
        out.setdefault(current or "", []).append(line)
    return {k: "".join(v) for k, v in out.items()}


class Run:
    """A finished run of the graph: status, exit code, logs, summary, parameters and bag.

    ``status`` is summary.json's (``ok``, ``diverged``, ``failed: <node>: <reason>``,
    ``interrupted``), or ``refused`` when run_sim refused the parameters (exit status 2, nothing
    was started); ``exit_code`` is run_sim's (0, 3, 1, 130, 2). ``output`` is what run_sim
    printed (for a live graph: nothing)."""

    def __init__(self, folder: str | Path, exit_code: int, output: str = "",
                 wall_time: float | None = None, domain: int | None = None):
        self.folder = Path(folder)
        self.exit_code = exit_code
        self.output = output
        self.wall_time = wall_time
        self.domain = domain
        self._bag = None
        self._summary = None
        self._params = None

    def __repr__(self) -> str:
        return f"Run({str(self.folder)!r}, status={self.status!r})"

    @classmethod
    def from_folder(cls, folder: str | Path) -> Run:
        """An existing run folder (its exit code told by its summary's status)."""
        run = cls(folder, 0)
        run.exit_code = exit_code_of(run.status) if run.summary else EXIT_REFUSED
        return run

    # --- what run_sim wrote -------------------------------------------------------------------
    @property
    def summary(self) -> dict[str, Any]:
        """summary.json ({} when there is none: the parameters were refused)."""
        if self._summary is None:
            try:
                self._summary = json.loads((self.folder / "summary.json").read_text())
            except (OSError, ValueError):
                self._summary = {}
        return self._summary

    @property
    def status(self) -> str:
        if self.summary.get("status"):
            return self.summary["status"]
        if self.exit_code == EXIT_REFUSED:
            return "refused"
        return f"failed: run_sim: exit status {self.exit_code}"

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.exit_code == 0

    @property
    def metrics(self) -> dict[str, Any]:
        """The summary's metrics (``ulpes_record.metrics.compute_metrics`` of the bag)."""
        return self.summary.get("metrics") or {}

    @property
    def params(self) -> dict[str, dict[str, Any]]:
        """The effective parameters (params.yaml): {node: {name: value}}, ``/**`` included."""
        if self._params is None:
            from ulpes_bringup.scenario import load_parameter_file

            path = self.folder / "params.yaml"
            self._params = load_parameter_file(path).sections if path.is_file() else {}
        return self._params

    def param(self, node: str, name: str, default: Any = None) -> Any:
        """One effective parameter, e.g. ``run.param("plant", "exo.torque_limit")``."""
        return self.params.get(node, {}).get(name, default)

    # --- logs ---------------------------------------------------------------------------------
    @property
    def logs(self) -> dict[str, str]:
        """{node: its log}: ``logs/<node>.log`` of a per-node graph (and of your own processes
        in a live graph); the one-process graph's ``logs/graph.log`` split by the node each line
        is tagged with (``graph``: the host's own lines)."""
        out: dict[str, str] = {}
        folder = self.folder / "logs"
        for f in sorted(folder.glob("*.log")) if folder.is_dir() else []:
            text = f.read_text(errors="replace")
            if f.stem == "graph":
                for tag, part in split_tagged_log(text).items():
                    out[tag or "graph"] = out.get(tag or "graph", "") + part
            else:
                out[f.stem] = text
        return out

    def log(self, node: str) -> str:
        """The log of ``node`` ("" if it has none)."""
        return self.logs.get(node, "")

    # --- the bag ------------------------------------------------------------------------------
    @property
    def bag(self) -> Path | None:
        """The bag folder (None for an unrecorded run)."""
        bag = self.folder / "bag"
        return bag if bag.is_dir() else None

    @property
    def reader(self):
        """``ulpes_record.bag_reader.Bag`` of the bag (topics, counts, run info, messages)."""
        if self._bag is None:
            if self.bag is None:
                raise GraphError(f"run {self.folder} has no bag (it was not recorded, or the "
                                 f"graph did not start: status {self.status!r})")
            from ulpes_record.bag_reader import Bag

            self._bag = Bag(self.bag)
        return self._bag

    def columns(self, topics: str | Iterable[str]):
        """Per-step numpy columns: ``run.columns("/ulpes/inner/state")["tracking_error[0]"]``
        (header stamps in s under ``header.stamp``, log times under ``log_time``); a list of
        topics gives {topic: columns}. A topic absent from the bag gives {}."""
        if isinstance(topics, str):
            return self.reader.columns([topics])[topics]
        return self.reader.columns(list(topics))

    def messages(self, topic: str) -> list[tuple[int, Any]]:
        """Every message of ``topic`` decoded, as [(log time ns, message)]."""
        return [(t, m) for _, t, m in self.reader.messages([topic])]


def _as_sets(sets) -> list[str]:
    """``--set`` strings from ["node.param=value", ...] or {"node.param": value}."""
    if isinstance(sets, Mapping):
        return [f"{key}={json.dumps(value)}" for key, value in sets.items()]
    return [str(s) for s in sets]


def run_sim_argv(repo: Path, out: Path, *, scenario=None, law=None, duration=None, seed=None,
                 params_files=(), sets=(), composition=None, record=True, plots=False,
                 quiet=True, args=(), engine: str = "graph") -> list[str]:
    """The run_sim command line of a test's run (``engine="direct"``: the same options to the
    direct engine, ``python -m ulpes_bringup.direct``)."""
    import sys

    program = (["-m", "ulpes_bringup.direct"] if engine == "direct"
               else [str(repo / "scripts" / "run_sim.py")])
    argv = [sys.executable, *program, "--out", str(out)]
    if quiet:
        argv.append("--quiet")
    if not plots:
        argv.append("--no-plots")
    if not record:
        argv.append("--no-record")
    for flag, value in (("--scenario", scenario), ("--law", law), ("--duration", duration),
                        ("--seed", seed), ("--composition", composition)):
        if value is not None:
            argv += [flag, str(value)]
    for f in params_files:
        argv += ["--params", str(f)]
    for s in _as_sets(sets):
        argv += ["--set", s]
    return argv + [str(a) for a in args]


def write_params_files(params, folder: Path, stem: str) -> list[Path]:
    """run_sim ``--params`` files from ``params``: paths, or mappings {node: {name: value}}
    written as partial parameter files ``folder/<stem>.params<i>.yaml``."""
    import yaml

    files = []
    for i, p in enumerate([params] if isinstance(params, (str, Path, Mapping)) else params):
        if isinstance(p, Mapping):
            f = Path(folder) / f"{stem}.params{i + 1}.yaml"
            f.write_text(yaml.safe_dump({node: {"ros__parameters": dict(v)}
                                         for node, v in p.items()}))
            p = f
        files.append(Path(p))
    return files


def default_timeout(duration: float | None) -> float:
    """Wall seconds a run may take: 10 × its sim time + 120 s (a loaded machine)."""
    return 10.0 * (40.0 if duration is None else float(duration)) + 120.0


class RunningRun:
    """run_sim going on in its own process group (:meth:`RunFactory.start`). Wait on it
    (:meth:`wait_for_sim_time`, :meth:`wait_for_log`), stop it like Ctrl-C
    (:meth:`interrupt`), then take the :class:`Run` (:meth:`result`). As a context manager it
    never leaves a process behind."""

    def __init__(self, argv: list[str], folder: Path, log_dir: Path, env: dict, cwd=None,
                 timeout: float | None = None):
        from ulpes_bringup.processes import NodeProcess

        self.folder = folder
        self.timeout = timeout
        self._t0 = time.monotonic()
        self.process = NodeProcess("run_sim", argv, env, log_dir, cwd=cwd,
                                   log_name=f"{folder.name}-{os.getpid()}-{id(self)}.run_sim")
        self._run: Run | None = None

    @property
    def pid(self) -> int:
        return self.process.proc.pid

    @property
    def output(self) -> str:
        """What run_sim printed so far."""
        try:
            return self.process.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def running(self) -> bool:
        return self.process.poll() is None

    def _plant_log(self) -> str:
        logs = self.folder / "logs"
        plant = logs / "plant.log"
        if plant.is_file():
            return plant.read_text(errors="replace")
        graph = logs / "graph.log"
        if graph.is_file():
            return split_tagged_log(graph.read_text(errors="replace")).get("plant", "")
        return ""

    def _wait(self, what: str, cond, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            found = cond()
            if found is not None:
                return found
            if not self.running():
                found = cond()
                if found is not None:
                    return found
                raise GraphError(f"run_sim ended (exit status {self.process.poll()}) before "
                                 f"{what}; its last lines:\n    " + _tail(self.output))
            if time.monotonic() > deadline:
                raise GraphError(f"no {what} within {timeout:g} s; run_sim's last lines:\n    "
                                 + _tail(self.output))
            time.sleep(0.05)

    def wait_for_sim_time(self, seconds: float, timeout: float = 120.0) -> float:
        """Wait until the plant has logged a sim time ≥ ``seconds`` (it logs a line every
        ``diagnostics.period``, 1 s of sim time by default; returns the sim time seen)."""
        def reached():
            times = [float(v) for v in re.findall(r"sim_time=([0-9.]+)", self._plant_log())]
            return max(times) if times and max(times) >= seconds - 1e-9 else None
        return self._wait(f"sim time {seconds:g} s in the plant's log", reached, timeout)

    def wait_for_log(self, node: str, text: str, timeout: float = 60.0) -> str:
        """Wait for a line of ``node``'s log that contains ``text``; returns the line."""
        def line():
            return next((ln for ln in Run(self.folder, 0).log(node).splitlines() if text in ln),
                        None)
        return self._wait(f"{text!r} in the log of {node}", line, timeout)

    def interrupt(self) -> None:
        """Ctrl-C: run_sim stops the graph in order and writes the summary (``interrupted``)."""
        self.process.signal(signal.SIGINT)

    def result(self, timeout: float | None = None) -> Run:
        """Wait for run_sim to end and return the :class:`Run`. Past ``timeout`` (default: the
        run's) run_sim is stopped and :class:`GraphError` raised."""
        if self._run is not None:
            return self._run
        timeout = self.timeout if timeout is None else timeout
        if not self.process.wait(timeout if timeout is not None else 1e9):
            out = self.output
            self.close()
            raise GraphError(f"run_sim did not finish within {timeout:g} s (run folder "
                             f"{self.folder}); it was stopped. Its last lines:\n    "
                             + _tail(out))
        self.process.finish_reading()
        out = self.output
        m = re.search(r"ROS_DOMAIN_ID (\d+)", out)
        self._run = Run(self.folder, self.process.poll(), out,
                        wall_time=round(time.monotonic() - self._t0, 2),
                        domain=int(m.group(1)) if m else None)
        return self._run

    def close(self) -> None:
        """Stop run_sim if it still runs: SIGINT (it stops its nodes), then SIGKILL (its nodes
        then get SIGTERM: they die with their parent)."""
        if self.running():
            self.interrupt()
            if not self.process.wait(30.0):
                self.process.signal(signal.SIGKILL)
                self.process.wait(5.0)
        self.process.finish_reading()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _tail(text: str, lines: int = 20) -> str:
    return "\n    ".join(text.rstrip().splitlines()[-lines:])


class RunFactory:
    """The ``ulpes_run`` fixture: ``ulpes_run(scenario=..., law=..., duration=..., ...)`` runs
    the graph to its end with ``scripts/run_sim.py`` and returns the :class:`Run`."""

    def __init__(self, base: Path, name=lambda: "run"):
        self.base = Path(base)
        self._name = name
        self._count = itertools.count(1)
        self._running: list[RunningRun] = []

    def _folder(self) -> Path:
        safe = re.sub(r"[^\w.-]+", "_", self._name())[:60]
        return self.base / f"{safe}-{next(self._count)}"

    def start(self, scenario=None, law=None, duration=None, seed=None, params=(), sets=(),
              composition=None, *, record=True, plots=False, out=None, cwd=None, timeout=None,
              args=(), env=None, prefix=(), engine: str = "graph") -> RunningRun:
        """Start run_sim and return at once (see :class:`RunningRun`). The arguments are those
        of :meth:`__call__`, and ``prefix``: what run_sim's command line is run under, e.g.
        ``hosts["a"].command([])`` (inside a network namespace, ``ulpes_hosts``)."""
        repo = repo_root()
        folder = Path(out) if out is not None else self._folder()
        folder = folder.resolve()
        folder.parent.mkdir(parents=True, exist_ok=True)
        self.base.mkdir(parents=True, exist_ok=True)
        argv = run_sim_argv(repo, folder, scenario=scenario, law=law, duration=duration,
                            seed=seed, params_files=write_params_files(params, self.base,
                                                                     folder.name),
                            sets=sets, composition=composition, record=record, plots=plots,
                            args=args, engine=engine)
        base_env = dict(os.environ if env is None else env)
        base_env.setdefault("MPLBACKEND", "Agg")
        running = RunningRun([*prefix, *argv], folder, self.base, base_env, cwd=cwd,
                             timeout=default_timeout(duration) if timeout is None else timeout)
        self._running.append(running)
        return running

    def __call__(self, scenario=None, law=None, duration=None, seed=None, params=(), sets=(),
                 composition=None, *, record=True, plots=False, out=None, cwd=None,
                 timeout=None, args=(), env=None, engine: str = "graph") -> Run:
        """Run the graph to its end and return the :class:`Run`.

        ``scenario``: a shipped name or a parameter file (run_sim's default: case1); ``law``,
        ``duration`` (sim s), ``seed``; ``params``: partial parameter files or mappings
        {node: {name: value}} (run_sim ``--params``, later wins); ``sets``: ["node.param=value"]
        or {"node.param": value} (run_sim ``--set``, applied last); ``composition``:
        ``one-process`` (run_sim's default) or ``per-node``. ``record``/``plots``: run_sim's
        ``--no-record``/``--no-plots`` (plots are off unless asked); ``out``: the run folder
        (default: a new folder under the session's temporary directory, named after the test);
        ``cwd``: run_sim's working directory; ``timeout``: wall seconds (default 10 × duration +
        120); ``args``: further run_sim arguments; ``env``: its environment (default: this
        process's). run_sim reserves its own ROS domain host-wide (``Run.domain``).
        ``engine="direct"``: the run by the direct engine (``ulpes_bringup.direct``: the same
        models, bag and metrics in one process without the middleware; no ROS domain)."""
        running = self.start(scenario, law, duration, seed, params, sets, composition,
                             record=record, plots=plots, out=out, cwd=cwd, timeout=timeout,
                             args=args, env=env, engine=engine)
        try:
            return running.result()
        finally:
            running.close()

    def close(self) -> None:
        """Stop whatever still runs (fixture teardown)."""
        for running in self._running:
            running.close()
        self._running.clear()


def exit_code_of(status: str) -> int:
    """run_sim's exit status for a summary status (``failed: ...`` -> 1)."""
    return EXIT_STATUS.get(status.split(":")[0], 1)
