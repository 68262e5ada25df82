"""How the project's test suite runs (``scripts/run_tests.py``, ``scripts/stress_tests.py``): the
two parallel phases, the workers, the serial tests, and the flags run_tests adds to pytest's.

With no path it runs every package's ``test/`` folder and the repository's ``tests/`` in
phases: the unit tests (``-m "not integration"``) first, then the integration tests, each in
parallel with pytest-xdist (every graph test reserves its own ROS domain host-wide, so workers
never share one; tests that share a module fixture stay on one worker, ``ulpes_testing``'s
``xdist_group``), then the tests marked ``serial`` alone (they change what every other test
uses). Any other arguments are passed to pytest unchanged (``-k funnel``, ``-m "not
integration"``, a path); the repository's tests still run in parallel unless ``-n``,
``-p no:xdist``, ``--pdb``, ``-s`` or ``--serial`` is given. ``--skip-slow`` leaves out the tests
marked ``slow``. A test folder outside the repository (a user's own tests, with the
``ulpes_testing`` plugin) runs from where it was called, as the caller asked (serially unless
``-n``), so its paths and ``--junitxml`` are the caller's. Exit code 5 (no tests collected) is
reported as a failure.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

#: Unit tests are CPU-bound: a worker a core.
UNIT_WORKERS = max(1, min(4, os.cpu_count() or 1))
#: Integration tests mostly wait (discovery, acknowledgements, lock-step round trips: the serial
#: suite used ~41 % of two cores), so they get more workers than cores (CONTRIBUTING.md: how
#: this was measured). ``$ULPES_TEST_WORKERS`` overrides it.
INTEGRATION_WORKERS = 4
WORKERS_ENV = "ULPES_TEST_WORKERS"
DURATIONS = "--durations=15"
OWN_FLAGS = ("--serial", "--skip-slow")


def integration_workers() -> int:
    try:
        return max(1, int(os.environ.get(WORKERS_ENV, INTEGRATION_WORKERS)))
    except ValueError:
        return INTEGRATION_WORKERS


def xdist_args(workers: int | None) -> list[str]:
    """pytest's arguments for ``workers`` xdist workers (none: in this process)."""
    return ["-n", str(workers), "--dist", "loadgroup"] if workers else []


def has(args: Sequence[str], *flags: str) -> bool:
    """Whether ``args`` holds one of ``flags`` (``--x``, ``--x=v``; ``-n4`` for ``-n``)."""
    return any(a == f or a.startswith(f + "=") or
               (len(f) == 2 and a.startswith(f) and a[2:].isdigit())
               for a in args for f in flags)


def serial_only(args: Sequence[str]) -> bool:
    """Whether pytest must run as the caller set it up: the caller chose workers or turned
    xdist off, or asked for what a worker cannot do (a debugger, output to the terminal)."""
    return (has(args, "-n", "--numprocesses", "--pdb", "--trace", "-s", "--capture")
            or any("no:xdist" in a for a in args))


def with_marker(args: Sequence[str], extra: str) -> list[str]:
    """``args`` with ``extra`` and-ed into its ``-m`` expression (or added as one)."""
    out, found = list(args), False
    for i, a in enumerate(out):
        if a == "-m" and i + 1 < len(out):
            out[i + 1], found = f"({out[i + 1]}) and ({extra})", True
        elif a.startswith("-m") and len(a) > 2:
            out[i], found = f"-m({a[2:].lstrip('=')}) and ({extra})", True
    return out if found else out + ["-m", extra]


def _paths(args: Sequence[str], base: Path) -> list[Path]:
    """The arguments that name an existing file or folder relative to ``base``."""
    return [(base / a.split("::")[0]).resolve() for a in args
            if not a.startswith("-") and (base / a.split("::")[0]).exists()]


def _pytest(args: list[str], workers: int | None) -> int:
    import pytest

    return int(pytest.main(list(args) + xdist_args(workers)))


PHASES = (("unit tests", "not integration and not serial", "unit"),
          ("integration tests", "integration and not serial", "integration"),
          ("serial tests", "serial", None))


def _phases(args: list[str], durations: bool) -> int:
    """The phases one after the other; every phase runs (CI reports every failure) unless
    ``-x``/``--maxfail`` asks to stop; the exit code is the worst (a phase that collected
    nothing does not count)."""
    import pytest

    workers = {"unit": UNIT_WORKERS, "integration": integration_workers(), None: None}
    stop_early = has(args, "-x", "--exitfirst", "--maxfail")
    codes, started = [], time.monotonic()
    for title, marker, kind in PHASES:
        n = workers[kind]
        print(f"run_tests: {title} (-m '{marker}', {f'{n} workers' if n else 'one at a time'})",
              flush=True)
        extra = [DURATIONS] if durations and not has(args, "--durations") else []
        codes.append(_pytest(with_marker(args, marker) + extra, n))
        if stop_early and codes[-1] not in (pytest.ExitCode.OK,
                                            pytest.ExitCode.NO_TESTS_COLLECTED):
            break
    print(f"run_tests: {len(codes)} phases in {time.monotonic() - started:.0f} s "
          f"(exit codes {', '.join(str(c) for c in codes)})", flush=True)
    ran = [c for c in codes if c != pytest.ExitCode.NO_TESTS_COLLECTED]
    return max(ran) if ran else int(pytest.ExitCode.NO_TESTS_COLLECTED)


def run(argv: Sequence[str], repo: Path, test_paths: Sequence[str]) -> int:
    """run_tests.py: the whole suite in phases, or pytest with the caller's arguments."""
    import pytest

    serial = "--serial" in argv
    args = [a for a in argv if a not in OWN_FLAGS]
    if "--skip-slow" in argv:
        args = with_marker(args, "not slow")
    outside = [p for p in _paths(args, Path.cwd()) if repo != p and repo not in p.parents]
    if outside:
        code = _pytest(args, None)
    else:
        os.chdir(repo)
        whole_suite = not _paths(args, repo)
        if whole_suite:
            args = list(test_paths) + args
        parallel = not serial and not serial_only(args)
        if parallel and not has(args, "--junitxml", "--junit-xml") and \
                not any(a.startswith("-m") for a in args):
            code = _phases(args, durations=whole_suite)
        else:
            extra = [DURATIONS] if whole_suite and not has(args, "--durations") else []
            code = _pytest(args + extra, integration_workers() if parallel else None)
    if code == pytest.ExitCode.NO_TESTS_COLLECTED:
        print("run_tests: no tests were collected; treating that as a failure", file=sys.stderr)
        code = 1
    return code
