"""Nothing lost by construction: a recorder that is stopped holds the lock-step plant instead of
losing steps, a killed recorder makes the run ``incomplete``, a full disk stops the run at once
naming the recorder (issue 32)."""
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import REPO
from test_run_sim import PER_STEP, _graph_processes
from ulpes_record.bag_reader import Bag, repair
from ulpes_record.metrics import plant_diagnostics
from ulpes_testing import assert_ok
from ulpes_testing.runs import run_sim_argv

pytestmark = pytest.mark.integration


def _recorder_pid(folder: Path, marker: str = "lib/ulpes_record/recorder") -> int:
    pids = [pid for pid in _graph_processes(folder)
            if marker in Path(f"/proc/{pid}/cmdline").read_text()]
    assert len(pids) == 1, pids
    return pids[0]


def _plant_log(folder: Path) -> str:
    return (folder / "logs" / "plant.log").read_text()


def test_a_stopped_recorder_holds_the_plant_and_the_bag_is_complete(ulpes_run):
    """SIGSTOP of the per-node recorder: the plant stops advancing once it is the window ahead
    (no deadline runs meanwhile), and after SIGCONT every step is in the bag, status ok."""
    sets = ["plant.command.timeout=1.0"]  # a hold longer than it must not count as a miss
    with ulpes_run.start(scenario="case1", law="uptac", duration=4.0, composition="per-node",
                         sets=sets) as running:
        running.wait_for_sim_time(1.0)
        recorder = _recorder_pid(running.folder)
        os.kill(recorder, signal.SIGSTOP)
        try:
            line = running.wait_for_log("plant", "holding step", timeout=60)
            held = int(re.search(r"holding step (\d+)", line).group(1))
            # The plant's step stops advancing: no new progress line for longer than
            # command.timeout (a condition held over that time, not a wait for something).
            before = _plant_log(running.folder).count("sim_time=")
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                assert _plant_log(running.folder).count("sim_time=") == before
                time.sleep(0.1)
        finally:
            os.kill(recorder, signal.SIGCONT)
        run = running.result()
    assert_ok(run)
    assert run.summary["recording_gaps"] == []
    counts = run.metrics["message_counts"]
    for topic in PER_STEP:
        assert counts[topic] >= 4000, (topic, counts[topic])
    assert all(v == 0 for v in run.metrics["missing_steps"].values()), run.metrics
    diag = plant_diagnostics(run.reader)
    assert diag["deadline_misses"] == 0 and diag["recorder_holds"] >= 1
    assert diag["longest_recorder_hold"] >= 1.5
    assert 1000 < held <= 4000
    assert not _graph_processes(run.folder)


def test_a_stopped_bag_writer_of_the_one_process_graph_holds_nothing_and_loses_nothing(ulpes_run):
    """SIGSTOP of the one-process graph's bag writer process: the hosted recorder takes the
    payloads at their publishers and its queue waits in memory, so the plant runs on unheld,
    thousands of steps past what was written, and after SIGCONT every step is in the bag."""
    with ulpes_run.start(scenario="case1", law="uptac", duration=10.0,
                         composition="one-process") as running:
        stopped_at = running.wait_for_sim_time(1.0)
        writer = _recorder_pid(running.folder, "ulpes_record.bag_process")
        os.kill(writer, signal.SIGSTOP)
        try:  # more steps than any window: a gate on this recorder would hold the plant
            running.wait_for_sim_time(stopped_at + 6.0)
        finally:
            os.kill(writer, signal.SIGCONT)
        run = running.result()
    assert_ok(run)
    assert run.summary["recording_gaps"] == []
    assert run.metrics["message_counts"]["/clock"] >= 10000
    assert all(v == 0 for v in run.metrics["missing_steps"].values()), run.metrics
    assert plant_diagnostics(run.reader)["recorder_holds"] == 0
    assert not _graph_processes(run.folder)


def test_a_killed_recorder_makes_the_run_incomplete_with_its_own_exit_status(ulpes_run):
    with ulpes_run.start(scenario="case1", law="uptac", duration=20.0,
                         composition="per-node") as running:
        running.wait_for_sim_time(1.0)
        os.kill(_recorder_pid(running.folder), signal.SIGKILL)
        run = running.result(timeout=120)
    assert run.exit_code == 5, run.output
    assert run.status.startswith("incomplete: /clock: "), run.status
    assert "of 20000 steps" in run.status, run.status
    assert run.summary["recorder_lost"] == "exited: killed by signal SIGKILL"
    assert "the recording is incomplete" in run.output
    assert not _graph_processes(run.folder)
    with pytest.raises(AssertionError, match="incomplete: /clock: .* of 20000 steps"):
        assert_ok(run)
    # what it wrote is in the bag: its completed chunks (the open one dies with the process)
    assert run.metrics["message_counts"]["/clock"] > 0


@pytest.mark.parametrize("composition", ["one-process", "per-node"])
def test_a_full_disk_stops_the_run_at_once_naming_the_recorder(ulpes_run, composition):
    """A file-size limit (RLIMIT_FSIZE, the run's every process) the bag reaches after ~2 s of
    a 20 s run: the recorder's named error, the graph stopped, the bag readable up to its last
    complete chunk, nothing left running."""
    limit = 1 << 20
    with ulpes_run.start(scenario="case1", law="uptac", duration=20.0, composition=composition,
                         prefix=["prlimit", f"--fsize={limit}"]) as running:
        run = running.result(timeout=180)
    assert run.exit_code == 1, run.output
    m = re.fullmatch(r"failed: recorder: disk full after (\d+) steps \((.+)\)", run.status)
    assert m, run.status
    written, path = int(m.group(1)), Path(m.group(2))
    assert path.parent == run.folder / "bag" and path.suffix == ".mcap"
    assert path.stat().st_size <= limit
    # Stopped at once: the plant did not run on to the run's end.
    log = run.log("plant")
    assert "run finished" not in log
    stopped = int(re.search(r"interrupted at step (\d+)", log).group(1))
    assert 0 < written <= stopped + 1000 and stopped < written + 5000, (written, stopped, log)
    bag = Bag(run.folder / "bag")
    n = len([t for _topic, _type, t, _data in bag.raw_messages(["/clock"])])
    assert 0 < n <= written
    fixed = Bag(repair(run.folder / "bag", run.folder / "repaired"))
    assert not fixed.truncated and fixed.topics["/clock"].count == n
    assert not _graph_processes(run.folder)


def test_a_run_folder_that_cannot_be_written_is_refused_before_anything_starts(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "run"
    res = subprocess.run(run_sim_argv(REPO, out, duration=1.0), capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"the run folder {out} cannot be written: Not a directory" in res.stderr
    assert "nothing was started" in res.stderr and "ROS_DOMAIN_ID" not in res.stdout
