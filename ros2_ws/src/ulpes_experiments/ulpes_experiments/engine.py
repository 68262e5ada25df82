"""Ray as the studies' engine: every run of a study is one Ray task that runs one graph.

- :func:`connect`: no address → ``ray.init()`` starts a local instance sized to this machine,
  with :data:`GRAPH_SLOTS` = :func:`graph_slots` (one per core, at most one per free ROS domain
  ID); ``--ray-address ADDR`` or ``RAY_ADDRESS`` → an existing cluster, whose nodes declare their
  own slots (``scripts/ray_node.py`` starts a node with them).
- Each task asks for one CPU and one graph slot, so a node never runs more graphs than it has
  cores or domain IDs; run_sim then reserves its domain host-wide (ulpes_bringup.domains), which
  also keeps graphs of two Ray nodes on one host apart.
- A task runs :func:`ulpes_experiments.runner.run_graph` into the study's ``--out`` (on a cluster,
  a filesystem every node mounts at the same path, like the repository itself), applies the
  study's analysis to the bag where it was written, and returns the summary: the tables need
  nothing else from the node.
- ``--engine``: ``graph`` runs each run as a run_sim graph; ``direct`` runs the same models in
  the task's own process with no middleware (``ulpes_bringup.direct``: the same metrics and,
  with ``--record``, bag, held to the graph's by ``tests/test_direct_engine.py``; without it the
  analysis runs on the run's columns in memory). Ray keeps its workers, so a direct run pays
  no start-up but its own (the laws it loads go with it).
- :func:`run_jobs` submits a study's runs (all at once, or one at a time with ``serial``),
  prints one progress line (done/total, failures, ETA), turns a failed task into a failed run,
  and on Ctrl-C cancels the outstanding tasks (each stops its run_sim with SIGINT; force-killed
  after a grace period), then shuts a local instance down: no Ray or graph process is left.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path

from ulpes_experiments.runner import TAG, RunSpec, read_summary, reusable, run_graph
from ulpes_experiments.tables import duration_text

GRAPH_SLOTS = "ulpes_graph_slots"
#: --engine: ``graph`` (run_sim) or ``direct`` (ulpes_bringup.direct); what the studies run on
#: unless told.
ENGINES = ("graph", "direct")
DEFAULT_ENGINE = "graph"
CANCEL_GRACE = 60.0  # wall seconds the cancelled runs get to stop their graphs cleanly


@dataclasses.dataclass
class Job:
    """One run of a study: what (``spec``), where (``run_dir``), and ``analyse(summary) -> dict``
    (a module-level function, run where the bag is; its result lands in ``summary["analysis"]``)."""

    name: str
    spec: RunSpec
    run_dir: Path
    analyse: Callable[[dict], dict] | None = None
    timeout: float | None = None
    retries: int = 2


def graph_slots(cores: int | None = None, domains=None) -> int:
    """Concurrent graphs this host can take: one per core (a lock-step graph keeps about one core
    busy: its three nodes take turns, the recorder adds ~0.35), at most one per free domain ID."""
    from ulpes_bringup.domains import free_domains, parse_range

    cores = cores or os.cpu_count() or 1
    free = len(free_domains(domains if domains is not None else parse_range()))
    return max(1, min(cores, free))


def connect(address: str | None = None, slots: int | None = None) -> str:
    """Join the cluster at ``address`` (or $RAY_ADDRESS), else start a local instance. Returns a
    description of what it connected to."""
    address = address or os.environ.get("RAY_ADDRESS") or None
    # Before Ray is imported (it reads the mode once): a cluster's token, if there is one; for a
    # new local instance token mode explicitly, which is Ray's default minus its warning.
    if address:
        use_token_auth()
    else:
        os.environ.setdefault("RAY_AUTH_MODE", "token")
    import ray

    if ray.is_initialized():
        return describe()
    common = dict(logging_level="WARNING", log_to_driver=False)
    if address:
        ray.init(address=address, **common)
        if not ray.cluster_resources().get(GRAPH_SLOTS):
            ray.shutdown()
            raise SystemExit(
                f"studies: the Ray cluster at {address} has no '{GRAPH_SLOTS}' resource, so no "
                "run could be placed: start its nodes with scripts/ray_node.py (or ray start "
                f"--resources '{{\"{GRAPH_SLOTS}\": N}}', N = concurrent graphs per host)")
    else:
        # "local": a new instance even when `ray start` left a cluster address on this machine
        ray.init(address="local", num_cpus=os.cpu_count() or 1,
                 resources={GRAPH_SLOTS: slots or graph_slots()}, include_dashboard=False,
                 object_store_memory=200 * 2**20, **common)
    return describe()


def use_token_auth() -> None:
    """Ray 2.60 starts clusters with token authentication when a token exists (~/.ray/auth_token,
    written by the first local instance) but does not use it by itself to join or drive one by
    address: set RAY_AUTH_MODE=token then (unless the user chose a mode). On a multi-machine
    cluster every node and the driver need the same token file or $RAY_AUTH_TOKEN."""
    if "RAY_AUTH_MODE" not in os.environ and (
            os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")
            or (Path.home() / ".ray" / "auth_token").is_file()):
        os.environ["RAY_AUTH_MODE"] = "token"


def free_slots() -> int:
    """Graph slots of the connected cluster not in use now (at least 1)."""
    import ray

    return max(1, int(ray.available_resources().get(GRAPH_SLOTS, 0)))


def describe() -> str:
    import ray

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    slots = int(ray.cluster_resources().get(GRAPH_SLOTS, 0))
    return f"Ray: {len(nodes)} node{'s' * (len(nodes) != 1)}, {slots} graph slots"


def shutdown() -> None:
    import ray

    if ray.is_initialized():
        ray.shutdown()


# ----- the task --------------------------------------------------------------------------------
def execute(job: Job, repo: Path, reuse: bool = False) -> dict:
    """Run one job here (in a Ray worker, or the driver): the graph, then the analysis."""
    summary = run_graph(job.spec, job.run_dir, repo, job.timeout, job.retries, reuse=reuse,
                        analyse=job.analyse)
    summary[TAG]["host"] = socket.gethostname()
    summary[TAG]["worker_pid"] = os.getpid()  # one per slot when Ray's workers stay warm
    try:
        import ray
        if ray.is_initialized():
            summary[TAG]["ray_node"] = ray.get_runtime_context().get_node_id()
    except Exception:  # not in Ray
        pass
    return with_analysis(job, summary)


def with_analysis(job: Job, summary: dict) -> dict:
    """``summary`` with ``job.analyse`` of its bag (a direct run without one brings its
    analysis, made on its columns in memory)."""
    if job.analyse is not None and summary.get("bag") and Path(summary["bag"]).exists():
        try:
            summary["analysis"] = job.analyse(summary)
        except Exception as exc:  # a damaged bag must not stop the study
            summary["analysis_error"] = f"{type(exc).__name__}: {exc}"
    return summary


_REMOTE = None


def _remote():
    global _REMOTE
    if _REMOTE is None:
        import ray
        _REMOTE = ray.remote(num_cpus=1, resources={GRAPH_SLOTS: 1}, max_retries=0)(execute)
    return _REMOTE


def failed_summary(job: Job, reason: str) -> dict:
    """A run whose task itself failed (worker died, node lost): a failed result with the reason."""
    summary = read_summary(job.run_dir)
    summary.setdefault("run_folder", str(job.run_dir))
    summary[TAG] = dict(job.spec.key_fields(), scenario_name=job.spec.scenario_name,
                        key=job.spec.key(), status="failed", reason=reason, reused=False,
                        recording_complete=False)
    return summary


# ----- progress --------------------------------------------------------------------------------
class Progress:
    """One line per study: ``sweep: 12/45 done (3 reused), 1 failed, 4 pending, 2m05s, ETA 6m``
    (pending = submitted, running or waiting for a graph slot).
    Rewritten in place on a terminal; a log gets one line per finished run."""

    def __init__(self, study: str, total: int, stream=None, now=time.monotonic):
        self.study, self.total, self.now = study, total, now
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = now()
        self.done = self.reused = self.failed = self.running = 0
        self._tty = getattr(self.stream, "isatty", lambda: False)()
        self._width = 0

    def eta(self) -> float | None:
        fresh = self.done - self.reused
        if fresh <= 0:
            return None
        return (self.now() - self.t0) / fresh * (self.total - self.done)

    def line(self) -> str:
        parts = [f"{self.study}: {self.done}/{self.total} done"]
        if self.reused:
            parts[0] += f" ({self.reused} reused)"
        parts.append(f"{self.failed} failed")
        if self.running:
            parts.append(f"{self.running} pending")
        parts.append(f"{duration_text(self.now() - self.t0)}")
        if self.done < self.total:
            parts.append(f"ETA {duration_text(self.eta())}")
        return ", ".join(parts)

    def finished(self, summary: dict, name: str = "") -> None:
        exp = summary.get(TAG) or {}
        self.done += 1
        self.reused += bool(exp.get("reused"))
        bad = exp.get("status") != "ok"
        self.failed += bad
        note = f"   last: {name} {exp.get('status')}" if name else ""
        if bad and exp.get("reason"):
            note += f" ({exp['reason']})"
        self.show(note)

    def show(self, note: str = "") -> None:
        text = self.line()
        if self._tty:
            full = text + note[:max(0, 150 - len(text))]
            self.stream.write("\r" + full.ljust(self._width))
            self._width = len(full)
        else:
            self.stream.write(text + note + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
        self._width = 0


# ----- a study ---------------------------------------------------------------------------------
class _Silent:
    """A stream that drops what is written (a study that prints its own progress)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


def run_jobs(study: str, jobs: list[Job], repo: Path, reuse: bool = False,
             serial: bool = False, stream=None, quiet: bool = False,
             engine: str | None = None, record: bool | None = None) -> list[dict]:
    """Run every job as a Ray task (connect first); the summaries in job order. Reused runs
    (same key, finished) are not submitted. KeyboardInterrupt cancels everything outstanding,
    shuts a local instance down and propagates. ``quiet``: no progress line per run (a study
    that shows its own); the cancellation notice is still written. ``engine``: every job's
    (``--engine``; None: each job's spec says); ``record``: whether direct runs keep their bags
    (None: each job's spec says)."""
    import ray

    if engine is not None or record is not None:
        jobs = [with_engine(job, engine or job.spec.engine, record) for job in jobs]
    progress = Progress(study, len(jobs), _Silent() if quiet else stream)
    results: list[dict | None] = [None] * len(jobs)
    todo = []
    for i, job in enumerate(jobs):
        old = (reusable(Path(job.run_dir), job.spec.key(), job.spec.engine, job.spec.record)
               if reuse else None)
        if old is not None:
            results[i] = with_analysis(job, old)
            progress.finished(results[i], job.name)
        else:
            todo.append(i)
    remote = _remote()
    pending: dict = {}
    queue = list(todo)
    repo = Path(repo).resolve()
    try:
        while queue or pending:
            while queue and (not serial or not pending):
                i = queue.pop(0)
                pending[remote.remote(jobs[i], repo, False)] = i
            progress.running = len(pending)
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    results[i] = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    results[i] = failed_summary(jobs[i], _short(exc))
                progress.running = len(pending)
                progress.finished(results[i], jobs[i].name)
            if not ready and progress._tty:
                progress.show()
    except KeyboardInterrupt:
        progress.close()
        cancel(list(pending), stream=stream)
        raise
    finally:
        progress.close()
    return results  # type: ignore[return-value]


def with_engine(job: Job, engine: str, record: bool | None = None) -> Job:
    """``job`` run on ``engine`` (one of :data:`ENGINES`); ``record``: a direct run keeps its
    bag (None: as the job's spec says)."""
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: one of {', '.join(ENGINES)}")
    record = job.spec.record if record is None else bool(record)
    return dataclasses.replace(job, spec=dataclasses.replace(job.spec, engine=engine,
                                                             record=record))


def cancel(refs: list, stream=None, grace: float = CANCEL_GRACE) -> None:
    """Cancel tasks: KeyboardInterrupt in each running one (its run_sim gets SIGINT and stops
    its graph), then force-kill what is left after ``grace``; then shut a local instance down."""
    import ray

    stream = stream if stream is not None else sys.stderr
    if refs:
        stream.write(f"studies: interrupted; cancelling {len(refs)} outstanding runs "
                     f"(stopping their graphs, up to {grace:.0f} s; Ctrl-C again to kill)\n")
        stream.flush()
        for r in refs:
            ray.cancel(r, force=False)
        left = refs
        try:
            deadline = time.monotonic() + grace
            while left and time.monotonic() < deadline:
                _, left = ray.wait(left, num_returns=len(left), timeout=1.0)
        except KeyboardInterrupt:
            pass
        # Force only what is still running: a force-cancel of a task that already ended hit a
        # fatal check in Ray 2.60's task manager ("Tried to complete task that was not
        # pending", seen under load in tests/test_studies.py; cf. ray-project/ray#39145).
        for r in left:
            try:
                ray.cancel(r, force=True)
            except Exception:
                pass
    shutdown()


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"Ray task failed: {type(exc).__name__}: {text[-1] if text else ''}"[:300]


# ----- command lines ---------------------------------------------------------------------------
def add_arguments(ap, engine: str = DEFAULT_ENGINE) -> None:
    """The options every study script takes; ``engine``: the study's default ``--engine``."""
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="run on the Ray cluster at ADDR (default: $RAY_ADDRESS, else a local "
                         "instance sized to this machine)")
    ap.add_argument("--serial", action="store_true",
                    help="one run at a time (still a Ray task; for timing comparisons)")
    ap.add_argument("--slots", type=int, default=None,
                    help="concurrent graphs of the local instance (default: min(cores, free ROS "
                         "domain IDs))")
    ap.add_argument("--composition", default=None,
                    help="run_sim --composition for every run (default: run_sim's own)")
    ap.add_argument("--engine", choices=ENGINES, default=engine,
                    help="graph: every run a ROS graph (run_sim); direct: the same models in "
                         "the run's worker with no middleware, the same metrics (and bag) "
                         f"(ulpes_bringup.direct; refused for real-time mode). Default: {engine}")
    ap.add_argument("--record", action="store_true",
                    help="with --engine direct: keep every run's bag, as the graph's runs do "
                         "(default: none; the metrics and the study's analysis are taken from "
                         "the run's columns in memory, the same values)")
    ap.add_argument("--cross-check", type=int, default=0, metavar="N",
                    help="then make N of the runs (ok ones, spread over the study) again on the "
                         "other engine and say whether their metrics are equal bit for bit "
                         "(a direct study's on the graph; default 0)")
    ap.add_argument("--reuse", action="store_true",
                    help="keep run folders that finished with exactly the same parameters")


def start(args, study: str, stream=None) -> None:
    stream = stream if stream is not None else sys.stderr
    t0 = time.monotonic()
    what = connect(args.ray_address, args.slots)
    stream.write(f"{study}: {what}{' (serial)' if args.serial else ''}, connected in "
                 f"{time.monotonic() - t0:.1f} s\n")
    stream.flush()


@contextlib.contextmanager
def session(study: str, args, interrupted: str = "nothing written"):
    """Connected to Ray with the command line's engine options for the ``with`` block, then
    disconnected (a local instance is shut down). Ctrl-C, SIGTERM (a batch system, `kill`) and
    SIGINT also when the shell started the study in the background with SIGINT ignored: the
    runs outstanding in :func:`run_jobs` are cancelled, Ray is shut down, ``<study>:
    interrupted; outstanding runs cancelled, <interrupted>`` is printed and the process exits
    with status 130."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    try:
        start(args, study)
        yield
    except KeyboardInterrupt:
        shutdown()
        sys.stderr.write(f"{study}: interrupted; outstanding runs cancelled, {interrupted}\n")
        raise SystemExit(130) from None
    finally:
        shutdown()


def cross_check_jobs(jobs: list[Job], summaries: list[dict], count: int
                     ) -> tuple[list[int], list[Job]]:
    """``count`` of a study's runs that finished ok, spread evenly over it, as jobs of the other
    engine (a direct run on the graph, a graph run on the direct engine) into a sibling folder
    ``<run folder>-<engine>``: (their indices, the jobs)."""
    ok = [i for i, s in enumerate(summaries) if (s.get(TAG) or {}).get("status") == "ok"]
    count = min(count, len(ok))
    if count <= 0:
        return [], []
    picked = list(dict.fromkeys(ok[round(k * (len(ok) - 1) / max(1, count - 1))]
                                for k in range(count)))
    out = []
    for i in picked:
        job = jobs[i]
        other = "graph" if job.spec.engine == "direct" else "direct"
        run_dir = Path(job.run_dir).with_name(f"{Path(job.run_dir).name}-{other}")
        out.append(dataclasses.replace(with_engine(job, other), run_dir=run_dir, analyse=None))
    return picked, out


def cross_check_result(jobs: list[Job], summaries: list[dict], picked: list[int],
                       checked: list[dict]) -> dict:
    """What the other engine made of the picked runs: their metrics and status against the
    study's, bit for bit. ``{"engine", "runs", "equal", "unequal": [run names]}``."""
    unequal = [jobs[i].name for i, other in zip(picked, checked, strict=True)
               if not (other.get("metrics") and other.get("metrics") == summaries[i].get("metrics")
                       and (other.get(TAG) or {}).get("status") == summaries[i][TAG]["status"])]
    engine = "graph" if jobs[picked[0]].spec.engine == "direct" else "direct"
    return {"engine": engine, "runs": len(picked), "equal": len(picked) - len(unequal),
            "unequal": unequal}


def cross_check_line(check: dict | None) -> str:
    """The sentence a study prints and writes with its results."""
    if not check:
        return ""
    other = "direct engine" if check["engine"] == "graph" else "graph"
    line = (f"Checked on the {check['engine']}: {check['runs']} of the study's runs, spread over "
            f"it, made again there; their metrics equal the {other}'s bit for bit in "
            f"{check['equal']} of {check['runs']}")
    if check["unequal"]:
        line += f" (not: {', '.join(check['unequal'])})"
    return line + "."


def run_study_checked(study: str, args, jobs: list[Job], repo: Path, bags: bool = False
                      ) -> tuple[list[dict], dict | None]:
    """:func:`run_study`, then ``--cross-check N`` of its runs made again on the other engine in
    the same session (:func:`cross_check_jobs`): (the summaries, :func:`cross_check_result` or
    None)."""
    with session(study, args):
        summaries = run_jobs(study, jobs, repo, reuse=args.reuse, serial=args.serial,
                             engine=getattr(args, "engine", None),
                             record=bags or bool(getattr(args, "record", False)))
        engines = {getattr(args, "engine", None) or j.spec.engine for j in jobs}
        count = int(getattr(args, "cross_check", 0) or 0)
        if count <= 0 or len(engines) != 1:
            return summaries, None
        ran_on = engines.pop()
        ran = [with_engine(j, ran_on) for j in jobs]
        picked, checks = cross_check_jobs(ran, summaries, count)
        if not picked:
            return summaries, None
        checked = run_jobs(f"{study} check", checks, repo, reuse=args.reuse, serial=args.serial)
        return summaries, cross_check_result(ran, summaries, picked, checked)


def run_study(study: str, args, jobs: list[Job], repo: Path, bags: bool = False
              ) -> list[dict]:
    """A study's runs with the command line's engine options (:func:`session`): connect, run,
    disconnect; Ctrl-C cancels, cleans up and exits 130. ``bags``: the study reads its runs'
    bags (its figures): direct runs keep them as ``--record`` would."""
    with session(study, args):
        return run_jobs(study, jobs, repo, reuse=args.reuse, serial=args.serial,
                        engine=getattr(args, "engine", None),
                        record=bags or bool(getattr(args, "record", False)))
