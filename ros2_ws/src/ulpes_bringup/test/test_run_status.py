"""run_sim's status of a run from the graph's outcome and the bag (no graph needed)."""
import json

from ulpes_bringup.run import EXIT_STATUS, judge_recording, run_status, writable_folder
from ulpes_common.outcome import EXIT_INCOMPLETE

GAPS = ["/clock: 2345 of 20000 steps", "/ulpes/plant/interaction: 2344 of 20000 steps"]


def test_the_status_names_what_the_bag_lacks_after_the_graphs_own_outcome():
    assert run_status(None, None, False) == "ok"
    assert run_status(None, None, False, GAPS) == "incomplete: " + "; ".join(GAPS)
    # the graph's own outcome first: what the bag lacks then follows from it
    assert run_status(("plant", "x"), None, False, GAPS) == "failed: plant: x"
    assert run_status(None, "diverged at t = 1 s", False, GAPS) == "diverged"
    assert run_status(None, None, True, GAPS) == "interrupted"
    assert EXIT_STATUS["incomplete"] == EXIT_INCOMPLETE == 5
    assert len(set(EXIT_STATUS.values())) == len(EXIT_STATUS)


def _judged(tmp_path, summary, status=0, lost=None):
    summary = {"status": "ok", **summary}
    code = judge_recording(summary, tmp_path, status, lost)
    written = json.loads((tmp_path / "summary.json").read_text()) \
        if (tmp_path / "summary.json").exists() else None
    return code, summary, written


def test_an_ok_run_whose_bag_lacks_steps_is_incomplete_and_written_so(tmp_path):
    code, summary, written = _judged(tmp_path, {"recording_gaps": GAPS},
                                     lost="exited: killed by signal SIGKILL")
    assert code == 5 and summary["status"].startswith("incomplete: /clock: 2345 of 20000")
    assert written == summary and written["recorder_lost"] == "exited: killed by signal SIGKILL"


def test_a_complete_bag_or_an_earlier_outcome_leaves_the_status_alone(tmp_path):
    assert _judged(tmp_path, {"recording_gaps": []}) == (0, {"status": "ok",
                                                             "recording_gaps": []}, None)
    code, summary, _ = _judged(tmp_path, {"status": "failed: plant: x", "recording_gaps": GAPS},
                               status=1)
    assert (code, summary["status"]) == (1, "failed: plant: x")


def test_a_lost_recorder_whose_bag_cannot_be_read_stays_a_failure(tmp_path):
    code, summary, written = _judged(tmp_path, {"metrics_error": "no mcap"},
                                     lost="exited: killed by signal SIGKILL")
    assert code == 1 and summary["status"] == "failed: recorder: exited: killed by signal SIGKILL"
    assert written["status"] == summary["status"]


def test_a_run_folder_that_cannot_be_written_is_named(tmp_path):
    assert writable_folder(tmp_path / "run") is None
    assert (tmp_path / "run" / "logs").is_dir() and not any((tmp_path / "run" / "logs").iterdir())
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    why = writable_folder(blocker / "run")
    assert why and "Not a directory" in why and str(blocker) in why
