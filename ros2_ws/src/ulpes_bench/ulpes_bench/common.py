"""What every benchmark records with its figures: the date, the commit, the command and the load
average, so that a figure in the README or ``docs/results/<bench>/`` names when and on what it
was measured (``stamp`` at the start, ``finish`` at the end)."""
from __future__ import annotations

import datetime
import os
import shlex
import subprocess
import sys
from pathlib import Path

#: ``ros2_ws/src/ulpes_bench/ulpes_bench/common.py`` -> the repository (also from a
#: ``--symlink-install`` install, whose files resolve into the source tree).
REPO = Path(__file__).resolve().parents[4]


def load_average() -> list[float]:
    """The 1-, 5- and 15-minute load averages (empty where the system has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def load_line() -> str:
    """``load average 1.05, 1.20, 1.31 on 2 cores``: what the benchmarks print at both ends."""
    load = load_average()
    if not load:
        return f"{os.cpu_count()} cores"
    return f"load average {', '.join(f'{v:.2f}' for v in load)} on {os.cpu_count()} cores"


def commit(repo: Path = REPO) -> tuple[str, bool]:
    """(short hash of HEAD, whether tracked files differ from it); ("?", False) outside git."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        changes = subprocess.run(["git", "-C", str(repo), "status", "--porcelain",
                                  "--untracked-files=no"], capture_output=True, text=True,
                                 timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "?", False
    if head.returncode != 0:
        return "?", False
    return head.stdout.strip(), bool(changes.stdout.strip())


def stamp(bench: str, argv=None, repo: Path = REPO) -> dict:
    """The head of a benchmark's JSON, taken at its start: ``bench``, ``date`` (UTC, ISO 8601 to
    the minute), ``commit`` (and ``dirty`` when tracked files differ from it), ``command``,
    ``cores`` and ``load_average: {start: [1, 5, 15 min]}``."""
    head, dirty = commit(repo)
    args = list(sys.argv[1:] if argv is None else argv)
    doc = {"bench": bench,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="minutes"),
           "commit": head}
    if dirty:
        doc["dirty"] = True
    doc.update({"command": shlex.join(["python3", "scripts/bench.py", bench, *args]),
                "cores": os.cpu_count(), "load_average": {"start": load_average()}})
    return doc


def finish(doc: dict) -> dict:
    """``doc`` with the load average at the end added."""
    doc["load_average"]["end"] = load_average()
    return doc


def provenance_line(doc: dict) -> str:
    """``2026-12-22 08:11 UTC, commit 43d069c (uncommitted changes), load average 2.8``: the
    first line a benchmark prints."""
    when = doc["date"].replace("T", " ").replace("+00:00", " UTC")
    dirty = " (uncommitted changes)" if doc.get("dirty") else ""
    return f"{when}, commit {doc['commit']}{dirty}; {load_line()}"
