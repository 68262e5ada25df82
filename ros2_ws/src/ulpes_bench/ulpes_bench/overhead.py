"""``bench.py overhead``: what ``python3 scripts/run_sim.py`` costs around its graph.

    python3 scripts/bench.py overhead [--duration 40] [--repeat 2] [--python python3]
                                      [--json FILE]

Runs run_sim as a user does (Case 1, UPTAC, recorded; its bootstrap included: the interpreter
is ``--python``, by default the first ``python3`` on PATH outside the project's venv) with and
without the figures, alternated, ``--repeat`` times each, and prints per run, in wall seconds:

* ``step 0``: from the command's start to the plant's step 0 (run_sim's ``--timings``: the
  process's start, its re-execution by the bootstrap included, to the plant's start-up line);
* ``1st line``: from the command's start to its first progress line (one simulated second
  later), seen from outside;
* ``graph``: the graph's wall time (summary.json's ``wall_time``: from starting the graph's
  processes to their exit);
* ``whole``, ``− graph``: the whole command, seen from outside, and what it takes beyond the
  graph;
* ``metrics``, ``figures``, ``exit``: after the graph stopped, reading the bag for the summary;
  drawing the figures; from the summary printed to the process gone.

Then, in this process, ``compute_metrics`` and ``write_plots`` of the first run's bag, each
from a freshly opened bag (its reading included; imports done before), median of ``--repeat``.
Timings depend on the machine and its load (printed at the start and the end): this is a
benchmark, never a test.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COLUMNS = ("step 0", "1st line", "graph", "whole", "− graph", "metrics", "figures", "exit")
#: run_sim's progress line (stderr, one line per tenth of the run when not on a terminal)
PROGRESS_MARK = " s sim  RTF "


def user_python(venv: Path) -> str:
    """The first ``python3`` on PATH outside ``venv`` (what a user types), else this one."""
    outside = [p for p in os.environ.get("PATH", "").split(os.pathsep)
               if p and not Path(p).resolve().is_relative_to(venv.resolve())]
    return shutil.which("python3", path=os.pathsep.join(outside)) or sys.executable


def run_once(repo: Path, python: str, out: Path, duration: float, plots: bool) -> dict:
    """One run_sim, timed from outside and by its own ``--timings``."""
    cmd = [python, str(repo / "scripts" / "run_sim.py"), "--duration", repr(float(duration)),
           "--out", str(out), "--timings"] + ([] if plots else ["--no-plots"])
    env = dict(os.environ)
    env.pop("ULPES_SIM_ENV", None)  # the bootstrap runs as for a user (a no-op once set up)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                            cwd=str(repo), stdin=subprocess.DEVNULL)
    first_line = None
    for raw in proc.stdout:
        if first_line is None and PROGRESS_MARK in raw.decode(errors="replace"):
            first_line = time.monotonic() - t0
    code = proc.wait()
    whole = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text())
    marks = summary.get("timings_s") or {}
    graph = float(summary["wall_time"])
    row = {"plots": plots, "exit_code": code, "status": summary.get("status"),
           "step 0": marks.get("step0"), "1st line": first_line, "graph": graph,
           "whole": whole, "− graph": whole - graph,
           "metrics": _between(marks, "graph_stopped", "metrics"),
           "figures": _between(marks, "metrics", "plots") if plots else None,
           "exit": None, "timings_s": marks}
    # the summary is printed right after the figures (or the metrics): from there to the exit
    last = marks.get("plots" if plots else "metrics")
    if last is not None:
        row["exit"] = max(0.0, whole - last)
    return row


def _between(marks: dict, a: str, b: str):
    return round(marks[b] - marks[a], 3) if a in marks and b in marks else None


def time_in_process(bag: Path, repeat: int) -> dict:
    """Median wall seconds of ``compute_metrics`` and of ``write_plots`` of ``bag``, each from a
    freshly opened bag, alternated ``repeat`` times (after one untimed call of each: imports and
    matplotlib's first-use costs are not counted)."""
    from ulpes_record.metrics import compute_metrics
    from ulpes_record.plots import write_plots

    times: dict[str, list[float]] = {"compute_metrics": [], "write_plots": []}
    with tempfile.TemporaryDirectory(prefix="bench_overhead_") as tmp:
        compute_metrics(bag)
        write_plots(bag, Path(tmp) / "warm-up", kinds=("a_cycles",))
        for _ in range(repeat):
            t = time.perf_counter()
            compute_metrics(bag)
            times["compute_metrics"].append(time.perf_counter() - t)
            t = time.perf_counter()
            write_plots(bag, Path(tmp) / "plots")
            times["write_plots"].append(time.perf_counter() - t)
    return {k: {"median_s": statistics.median(v), "runs_s": v} for k, v in times.items()}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def table(rows: list[dict]) -> str:
    lines = [f"{'run':16s}" + "".join(f"{c:>10s}" for c in COLUMNS), "-" * (16 + 10 * len(COLUMNS))]
    for i, r in enumerate(rows):
        name = f"{'plots' if r['plots'] else 'no plots'} #{i // 2 + 1}"
        lines.append(f"{name:16s}" + "".join(f"{_fmt(r[c]):>10s}" for c in COLUMNS))
    return "\n".join(lines)


def main(argv=None, repo: Path | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.py overhead",
                                 description="What run_sim costs around its graph (Case 1, "
                                 "UPTAC, recorded): start-up, metrics, figures, exit.")
    ap.add_argument("--duration", type=float, default=40.0, help="simulated seconds (40)")
    ap.add_argument("--repeat", type=int, default=2, help="runs with and without plots (2)")
    ap.add_argument("--python", default=None,
                    help="the interpreter that starts run_sim (default: python3 on PATH "
                         "outside the venv)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    from .common import REPO, finish, load_line, provenance_line, stamp

    repo = Path(repo or REPO)
    python = args.python or user_python(repo / ".venv")
    head = {**stamp("overhead", argv, repo), "duration": args.duration, "python": python}
    print(f"bench_run_overhead: Case 1, {args.duration:g} s, {python}; {provenance_line(head)}",
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_overhead_") as tmp:
        for i in range(args.repeat):
            for plots in (True, False):
                out = Path(tmp) / f"run{i}_{'plots' if plots else 'noplots'}"
                rows.append(run_once(repo, python, out, args.duration, plots))
        print(table(rows), flush=True)
        in_process = time_in_process(Path(tmp) / "run0_plots" / "bag", max(1, args.repeat))
    print(f"in this process, the first run's bag: compute_metrics "
          f"{in_process['compute_metrics']['median_s']:.2f} s, write_plots "
          f"{in_process['write_plots']['median_s']:.2f} s (medians of {max(1, args.repeat)})")
    finish(head)
    print(f"({load_line()} at the end)")
    if args.json:
        args.json.write_text(json.dumps({**head, "runs": rows, "in_process": in_process},
                                        indent=1))
    return 0 if all(r["exit_code"] == 0 for r in rows) else 1
