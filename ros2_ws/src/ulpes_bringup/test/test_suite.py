"""run_tests.py's logic (ulpes_bringup.suite): the phases, the workers and the flags it adds."""
from __future__ import annotations

import pytest

from ulpes_bringup import suite


def test_marker_is_anded_into_the_callers_expression_or_added():
    assert suite.with_marker(["-k", "x"], "not slow") == ["-k", "x", "-m", "not slow"]
    assert suite.with_marker(["-m", "integration"], "not slow") == \
        ["-m", "(integration) and (not slow)"]
    assert suite.with_marker(["-mlint"], "not slow") == ["-m(lint) and (not slow)"]


@pytest.mark.parametrize("args,serial", [
    ([], False), (["-k", "funnel"], False), (["-x"], False),
    (["-n", "2"], True), (["-n4"], True), (["--numprocesses=3"], True),
    (["-p", "no:xdist"], True), (["--pdb"], True), (["-s"], True), (["--capture=no"], True),
])
def test_the_caller_keeps_one_process_when_they_asked_for_it(args, serial):
    assert suite.serial_only(args) is serial


def test_workers_come_from_the_environment(monkeypatch):
    monkeypatch.setenv(suite.WORKERS_ENV, "3")
    assert suite.integration_workers() == 3
    monkeypatch.setenv(suite.WORKERS_ENV, "lots")
    assert suite.integration_workers() == suite.INTEGRATION_WORKERS
    assert suite.xdist_args(None) == []
    assert suite.xdist_args(2) == ["-n", "2", "--dist", "loadgroup"]


@pytest.fixture
def calls(monkeypatch, tmp_path):
    """What run() would hand pytest, phase by phase (pytest itself is not started)."""
    seen, codes = [], {}

    def fake(args, workers):
        seen.append((args, workers))
        marker = args[args.index("-m") + 1] if "-m" in args else None
        return codes.get(marker, 0)

    monkeypatch.setattr(suite, "_pytest", fake)
    repo = tmp_path / "repo"
    (repo / "tests").mkdir(parents=True)
    monkeypatch.chdir(repo)
    return seen, codes, repo


def test_the_whole_suite_runs_unit_then_integration_then_serial(calls):
    seen, codes, repo = calls
    assert suite.run([], repo, ["tests"]) == 0
    markers = [a[a.index("-m") + 1] for a, _ in seen]
    assert markers == ["not integration and not serial", "integration and not serial", "serial"]
    assert [w for _, w in seen] == [suite.UNIT_WORKERS, suite.integration_workers(), None]
    assert all(a[0] == "tests" and suite.DURATIONS in a for a, _ in seen)
    seen.clear()
    assert suite.run(["tests"], repo, ["tests"]) == 0  # a path of the repository: no durations
    assert len(seen) == 3 and not any(suite.DURATIONS in a for a, _ in seen)


def test_a_failing_phase_fails_the_run_and_the_others_still_run(calls):
    seen, codes, repo = calls
    codes["not integration and not serial"] = 1
    assert suite.run([], repo, ["tests"]) == 1
    assert len(seen) == 3
    seen.clear()
    assert suite.run(["-x"], repo, ["tests"]) == 1  # -x: stop after the failing phase
    assert len(seen) == 1


def test_a_phase_that_collects_nothing_does_not_count_but_nothing_at_all_fails(calls):
    seen, codes, repo = calls
    codes["serial"] = 5
    assert suite.run([], repo, ["tests"]) == 0
    codes.update({"not integration and not serial": 5, "integration and not serial": 5})
    assert suite.run([], repo, ["tests"]) == 1


def test_a_callers_marker_or_serial_flag_is_one_pytest_run(calls):
    seen, codes, repo = calls
    assert suite.run(["-m", "not integration"], repo, ["tests"]) == 0
    assert seen == [(["tests", "-m", "not integration", suite.DURATIONS],
                     suite.integration_workers())]
    seen.clear()
    assert suite.run(["--serial", "--skip-slow", "tests"], repo, ["tests"]) == 0
    assert seen == [(["tests", "-m", "not slow"], None)]


def test_a_folder_outside_the_repository_runs_as_the_caller_asked(calls, tmp_path, monkeypatch):
    seen, codes, repo = calls
    mine = tmp_path / "my_tests"
    mine.mkdir()
    monkeypatch.chdir(tmp_path)
    assert suite.run(["my_tests", "--junitxml=r.xml"], repo, ["tests"]) == 0
    assert seen == [(["my_tests", "--junitxml=r.xml"], None)]
