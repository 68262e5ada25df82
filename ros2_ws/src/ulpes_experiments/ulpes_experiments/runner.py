"""One run of the graph for a study: ``scripts/run_sim.py`` (quiet, no plots) in its run folder.

:class:`RunSpec` is everything that decides a run's result: the scenario's content, the
overrides, law, duration, seed and composition. Its :meth:`RunSpec.key` (a hash of all of them)
is stored in the run folder's ``summary.json``; a later study reuses the folder only if the key,
and so every parameter, is the same (:func:`reusable`).

``RunSpec.engine``: ``graph`` (run_sim, the ROS graph) or ``direct`` (``ulpes_bringup.direct``:
the same models in one process, no middleware, in this process: the same run folder and metrics,
equal to the graph's by contract, ``tests/test_direct_engine.py``; the bag only with
``RunSpec.record``, else the analysis runs on the run's columns in memory). The engine is not
part of the key: a direct run may reuse a graph run's folder; a graph run never reuses a direct
one (the graph's result is what the direct engine is checked against).

:func:`run_graph` runs one spec: a wall-clock timeout, the retry of a run whose recording is
incomplete (the runs are deterministic: only the recording can differ), the classification of the
outcome (:func:`classify`) with a reason. It never raises for a run that failed, diverged or timed
out: that is a result. Ctrl-C (KeyboardInterrupt, also what Ray's ``cancel`` raises in a task)
stops run_sim with SIGINT, so it shuts its graph down.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ulpes_experiments.variants import (
    canonical_json,
    content_hash,
    plain,
    scenario_variant,
    write_scenario,
)
from ulpes_record.metrics import PER_STEP_TOPICS, recording_gaps

#: the summary key our record of a run goes under
TAG = "experiment"
#: final statuses of a run; ``timeout`` and ``interrupted`` are never reused; ``incomplete``: the
#: graph ran but its bag lacks steps (run_sim's exit status 5): not a result, retried
STATUSES = ("ok", "diverged", "failed", "incomplete", "timeout", "interrupted")


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What one run is. ``scenario`` is the base scenario's content (a dict), ``scenario_name``
    only a label; ``composition`` is passed to run_sim only when set."""

    scenario: Mapping
    law: str
    duration: float
    seed: int | None = None
    overrides: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    composition: str | None = None
    scenario_name: str = "scenario"
    engine: str = "graph"
    #: a direct run's bag: kept (True) or not (False: the metrics and the analysis from the
    #: run's columns in memory); a graph run always records. Not part of the key.
    record: bool = False

    def key_fields(self) -> dict:
        return {"scenario_sha256": content_hash(self.scenario), "overrides": plain(self.overrides),
                "law": self.law, "duration": float(self.duration),
                "seed": None if self.seed is None else int(self.seed),
                "composition": self.composition}

    def key(self) -> str:
        """Reuse key: SHA-256 over every parameter of the run."""
        return hashlib.sha256(canonical_json(self.key_fields()).encode()).hexdigest()[:32]

    def variant(self) -> dict:
        return scenario_variant(self.scenario, self.overrides)

    def argv(self, scenario_file: Path, run_dir: Path, repo: Path) -> list[str]:
        cmd = [sys.executable, str(Path(repo) / "scripts" / "run_sim.py"),
               "--scenario", str(scenario_file), "--law", self.law,
               "--duration", repr(float(self.duration)), "--out", str(run_dir), "--quiet",
               "--no-plots"]
        if self.seed is not None:
            cmd += ["--seed", str(int(self.seed))]
        if self.composition:
            cmd += ["--composition", self.composition]
        return cmd


def default_timeout(duration: float) -> float:
    """Wall seconds allowed per attempt: generous for a loaded machine (RTF ~0.1) plus start-up."""
    return 10.0 * float(duration) + 120.0


# ----- outcome (pure) -------------------------------------------------------------------------
def classify(returncode, summary: Mapping | None, plant_log: str = "",
             output: str = "") -> tuple[str, str]:
    """(status, reason) of a finished run_sim from its exit status (or ``"timeout"``), its
    summary, the plant's log and run_sim's own output.

    Accepts today's summary statuses (``ok``/``failed``/``interrupted``, divergence seen in the
    plant log) and the newer ones (``diverged``, ``failed: <node>: <reason>``). Status is one of
    :data:`STATUSES`; reason says why for anything but ok."""
    summary = summary or {}
    status = str(summary.get("status") or "")
    if returncode == "timeout":
        return "timeout", "no result within the timeout; run_sim was stopped"
    if status == "interrupted" or returncode in (130, -signal.SIGINT):
        return "interrupted", "interrupted"
    diverged_line = next((ln.strip() for ln in plant_log.splitlines() if "diverged" in ln), "")
    if status == "diverged" or diverged_line:
        return "diverged", (_after(diverged_line, "]: ") or str(summary.get("diverged") or "")
                            or "plant diverged")
    if status == "ok" and returncode == 0:
        return "ok", ""
    if status.startswith("incomplete:"):  # the metrics would be of a part of the run
        return "incomplete", status[len("incomplete:"):].strip()
    if status.startswith("failed:"):
        return "failed", status[len("failed:"):].strip()
    return "failed", _failure_reason(returncode, output)


def _after(line: str, sep: str) -> str:
    return line.split(sep, 1)[1].strip() if sep in line else line.strip()


def _failure_reason(returncode, output: str) -> str:
    """The line of run_sim's output that says what went wrong, else the exit status. A line that
    ends with ':' (a list of parameter errors follows) gets the indented lines after it."""
    raw = [ln.rstrip() for ln in output.splitlines() if ln.strip()]
    lines = [ln.strip() for ln in raw]
    for ln in reversed(lines):  # run_sim names the node that died
        if ln.startswith("run_sim: node '"):
            return ln[len("run_sim: "):].split(". Its last log lines")[0]
    for i, ln in enumerate(lines):  # a list of errors: run_sim refused the parameters
        if ln.startswith("run_sim: ") and ln.endswith(":") and "error" in ln:
            details = [d.strip() for d in raw[i + 1:] if d.startswith((" ", "\t"))]
            return "; ".join([ln[len("run_sim: "):].rstrip(":")] + details)[:500]
    for ln in reversed(lines):  # a start-up error (SystemExit message, usage error, traceback)
        if ": error: " in ln:
            return ln.split(": error: ", 1)[1]
        if ln.startswith("run_sim: ") and not ln.startswith(("run_sim: scenario", "run_sim: run "
                                                             "folder", "run_sim: ok")):
            return ln[len("run_sim: "):]
        if "Error" in ln.split(":")[0]:
            return ln
    return f"run_sim exited with status {returncode}"


def recording_complete(summary: Mapping, duration: float, dt: float = 1e-3) -> bool:
    """Whether the bag holds every step of the per-step topics (no gaps; for a run that ended
    normally, at least duration/dt messages each). The recorder can miss a topic's start when
    it discovers it late; such a run is retried by :func:`run_graph`."""
    m = (summary or {}).get("metrics") or {}
    counts, missing = m.get("message_counts") or {}, m.get("missing_steps") or {}
    n = [counts.get(t) or 0 for t in PER_STEP_TOPICS]
    if min(n) == 0 or any(missing.get(t) != 0 for t in PER_STEP_TOPICS):
        return False
    if summary.get("status") == "ok":
        return not recording_gaps(m, round(duration / dt))
    return max(n) - min(n) <= 2


def read_summary(run_dir: Path) -> dict:
    try:
        return json.loads((Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def reusable(run_dir: Path, key: str, engine: str = "graph", record: bool = False
             ) -> dict | None:
    """The finished summary in ``run_dir`` if it was made with this key (same parameters), its
    status is final (not timeout/interrupted) and its recording complete; else None. A
    ``graph`` run reuses only a graph run's folder, a ``direct`` one either; a run that is to
    keep its bag (``record``) only a folder that has one."""
    old = read_summary(run_dir)
    exp = old.get(TAG) or {}
    if engine == "graph" and exp.get("engine", "graph") != "graph":
        return None
    if (engine == "direct" and record and exp.get("status") in ("ok", "diverged")
            and not (Path(run_dir) / "bag").is_dir()):
        return None
    if (exp.get("key") == key and exp.get("status") in ("ok", "diverged", "failed")
            and exp.get("recording_complete")):
        old[TAG]["reused"] = True
        return old
    return None


# ----- running --------------------------------------------------------------------------------
def run_graph(spec: RunSpec, run_dir: Path, repo: Path, timeout: float | None = None,
              retries: int = 2, reuse: bool = False, analyse=None) -> dict:
    """Run ``spec`` on its engine into ``run_dir`` (replacing what is there, unless ``reuse``
    finds the same run finished). Returns run_sim's summary plus ``experiment`` = {status,
    reason, key, the spec's fields, engine, wall_time (last attempt), wall_time_total, attempts,
    returncode, recording_complete, reused}; also written to ``run_dir/summary.json``.
    ``analyse(summary)``: a direct run without a bag is analysed here, on its columns in memory
    (``summary["analysis"]``, or ``analysis_error``; kept in summary.json for a reuse); a run
    with a bag is analysed by the caller, where the bag is."""
    run_dir = Path(run_dir).resolve()
    key = spec.key()
    if reuse:
        old = reusable(run_dir, key, spec.engine, spec.record)
        if old is not None:
            return old
    total = 0.0
    for attempt in range(1, retries + 2):
        summary = _run_once(spec, key, run_dir, Path(repo), timeout, analyse)
        exp = summary[TAG]
        total += exp["wall_time"]
        exp["attempts"], exp["wall_time_total"] = attempt, round(total, 1)
        # A direct run records what it computes: another attempt would give the same bag.
        if (exp["recording_complete"] or exp["status"] in ("timeout", "interrupted")
                or spec.engine == "direct"):
            break
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _child_setup() -> None:
    """In run_sim, before exec: SIGTERM if the caller (a Ray worker) dies, even by SIGKILL (run_sim
    then stops its graph; its nodes die with it the same way), and SIGINT/SIGTERM unblocked with
    default handlers. A Ray worker blocks SIGINT, and a blocked mask is inherited: without this
    the nodes ignore the SIGINT that ends a run and are killed 25 s later, losing the recorder's
    last chunk."""
    import ctypes
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)


def _run_once(spec: RunSpec, key: str, run_dir: Path, repo: Path, timeout, analyse=None
              ) -> dict:
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    scen_file = write_scenario(spec.variant(), run_dir / f"{spec.scenario_name}.yaml")
    cmd = spec.argv(scen_file, run_dir, repo)
    timeout = timeout if timeout is not None else default_timeout(spec.duration)
    if spec.engine == "direct":
        return _run_direct(spec, key, run_dir, repo, timeout, cmd[2:], analyse)
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    t0 = time.monotonic()
    with open(run_dir / "run_sim.out", "w") as out:
        # Own session: a terminal's Ctrl-C reaches the study, which stops this run in order.
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, env=env,
                                cwd=str(repo), preexec_fn=_child_setup)
        try:
            code: Any = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            code = "timeout"
            stop(proc)
        except BaseException:  # KeyboardInterrupt (Ctrl-C, Ray cancel), SystemExit
            stop(proc)
            raise
    wall = time.monotonic() - t0
    summary = read_summary(run_dir)
    status, reason = classify(code, summary, _read(run_dir / "logs" / "plant.log"),
                              _read(run_dir / "run_sim.out"))
    return _tagged(spec, key, run_dir, code, wall, status, reason, summary)


def _tagged(spec: RunSpec, key: str, run_dir: Path, code, wall: float, status: str,
            reason: str, summary: dict) -> dict:
    """``summary`` with our record of the run (:data:`TAG`), also written to the folder."""
    summary.setdefault("run_folder", str(run_dir))
    summary[TAG] = dict(spec.key_fields(), scenario_name=spec.scenario_name, key=key,
                        engine=spec.engine, status=status, reason=reason,
                        wall_time=round(wall, 1), reused=False, returncode=code,
                        recording_complete=recording_complete(summary, spec.duration))
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _run_direct(spec: RunSpec, key: str, run_dir: Path, repo: Path, timeout: float,
                options: list[str], analyse=None) -> dict:
    """``spec`` by the direct engine, in this process, with run_sim's options (and
    ``--no-record`` unless ``spec.record``): what run_sim would print goes to ``run_sim.out``.
    Without a bag, ``analyse`` runs on the run's columns here. Ctrl-C (or Ray's cancel) ends the
    run, then propagates."""
    import contextlib

    from ulpes_bringup import direct

    if not spec.record:
        options = [*options, "--no-record"]
    t0 = time.monotonic()
    columns = None
    with direct.no_cyclic_gc():  # until the run's columns are gone (see no_cyclic_gc)
        with open(run_dir / "run_sim.out", "w") as out, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(out):
            try:
                code, columns = direct.run_folder(options, repo=repo, deadline=t0 + timeout)
            except SystemExit as exc:  # run_sim's own usage error: a failed run, not a task's
                code = exc.code if isinstance(exc.code, int) else 2
        if code == 130:
            raise KeyboardInterrupt
        summary = read_summary(run_dir)
        if columns is not None and analyse is not None and summary.get("metrics"):
            try:
                summary["analysis"] = analyse(dict(summary, bag=columns))
            except Exception as exc:  # as for a bag: a failing analysis must not stop the study
                summary["analysis_error"] = f"{type(exc).__name__}: {exc}"
        del columns
    wall = time.monotonic() - t0
    status, reason = classify(code, summary, "", _read(run_dir / "run_sim.out"))
    return _tagged(spec, key, run_dir, code, wall, status, reason, summary)


def stop(proc: subprocess.Popen) -> None:
    """Stop our own run_sim child: SIGINT (it shuts its graph down), then SIGKILL its group."""
    if proc.poll() is not None:
        return
    try:
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(timeout=40)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)
