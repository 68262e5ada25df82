"""stress_tests: the test suite (by default its integration tests) run K times with N CPU hogs
beside it, and per test how often it failed.

    python3 scripts/stress_tests.py [--hogs N] [--repeat K] [--serial] [pytest args ...]

CI and users run on two loaded cores; a test that passes on a quiet machine and fails on a busy
one is a race (a wait on time instead of on a condition, a gate that misses a topic). The hogs
are plain busy loops, one process each, at the same priority as the tests, killed at the end
however the run ends. Each repetition is one pytest process writing JUnit XML; the table counts
a test as failed in a repetition when it failed or errored there. Exit status 1 if any did.
Each repetition runs as ``run_tests.py`` runs the integration tests: in parallel
(:func:`ulpes_bringup.suite.xdist_args`; the tests marked ``serial`` are left out, they never run
beside others), unless ``--serial`` or the pytest arguments choose otherwise.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

from ulpes_bringup import suite

_HOG = "while True:\n    pass\n"


def start_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` busy-loop processes (each its own process group, so one killpg ends it)."""
    return [subprocess.Popen([sys.executable, "-c", _HOG], start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(n)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    for h in hogs:
        if h.poll() is None:
            try:
                os.killpg(h.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        h.wait()


def junit_outcomes(path: Path) -> dict[str, str]:
    """test id (``file::name``) -> passed | failed | skipped, from one JUnit XML report."""
    out: dict[str, str] = {}
    for case in ET.parse(path).getroot().iter("testcase"):
        classname, name = case.get("classname", ""), case.get("name", "")
        test_id = f"{classname.replace('.', '/')}.py::{name}" if classname else name
        if case.find("failure") is not None or case.find("error") is not None:
            out[test_id] = "failed"
        elif case.find("skipped") is not None:
            out.setdefault(test_id, "skipped")
        else:
            out.setdefault(test_id, "passed")
    return out


def format_table(runs: list[dict[str, str]]) -> str:
    """Per test: repetitions run and failed (the failing ones first)."""
    seen: Counter = Counter()
    failed: Counter = Counter()
    for outcomes in runs:
        for test_id, result in outcomes.items():
            if result != "skipped":
                seen[test_id] += 1
            if result == "failed":
                failed[test_id] += 1
    width = max([len(t) for t in seen] + [4])
    lines = [f"{'test':<{width}}  runs  failed", "-" * (width + 14)]
    for test_id in sorted(seen, key=lambda t: (-failed[t], t)):
        lines.append(f"{test_id:<{width}}  {seen[test_id]:4d}  {failed[test_id]:6d}")
    total = sum(failed.values())
    lines.append(f"{len(seen)} tests, {len(runs)} repetitions, {total} failure"
                 f"{'s' if total != 1 else ''} in {sum(1 for t in failed if failed[t])} tests")
    return "\n".join(lines)


def main(argv: list[str] | None = None, default_paths: list[str] = ()) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside the tests "
                    "(default 2: both cores of this machine busy)")
    ap.add_argument("--repeat", type=int, default=3, help="how many times to run (default 3)")
    ap.add_argument("--serial", action="store_true",
                    help="one test at a time (default: the integration workers of run_tests)")
    args, pytest_args = ap.parse_known_args(argv)
    parallel = not args.serial and not suite.serial_only(pytest_args)
    if not any(not a.startswith("-") and Path(a.split("::")[0]).exists() for a in pytest_args):
        marker = "integration and not serial" if parallel else "integration"
        pytest_args = list(default_paths) + suite.with_marker(pytest_args, marker)
    elif parallel:
        pytest_args = suite.with_marker(pytest_args, "not serial")
    if parallel:
        pytest_args += suite.xdist_args(suite.integration_workers())
    runs: list[dict[str, str]] = []
    hogs = start_hogs(args.hogs)
    try:
        with tempfile.TemporaryDirectory(prefix="ulpes-stress-") as tmp:
            for k in range(args.repeat):
                report = Path(tmp) / f"run{k}.xml"
                t0 = time.monotonic()
                code = subprocess.call([sys.executable, "-m", "pytest", "-q", "-p",
                                        "no:cacheprovider", f"--junitxml={report}",
                                        *pytest_args])
                outcomes = junit_outcomes(report) if report.is_file() else {}
                n_failed = sum(1 for r in outcomes.values() if r == "failed")
                print(f"stress_tests: repetition {k + 1}/{args.repeat} with {args.hogs} hogs: "
                      f"exit {code}, {n_failed} failed, {time.monotonic() - t0:.0f} s",
                      flush=True)
                if not outcomes and code not in (0, 5):
                    outcomes = {f"<pytest exit {code}, repetition {k + 1}>": "failed"}
                runs.append(outcomes)
    except KeyboardInterrupt:
        print("stress_tests: interrupted", file=sys.stderr)
    finally:
        stop_hogs(hogs)
    print(format_table(runs))
    return 1 if any(r == "failed" for o in runs for r in o.values()) else 0
