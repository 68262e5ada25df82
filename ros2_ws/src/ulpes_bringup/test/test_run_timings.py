"""run_sim's ``--timings`` marks and ``processes.exit_process`` (an exit without the
interpreter's teardown that still does what a normal exit does first)."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from ulpes_bringup.run import Timings, process_age_s


def test_process_age_counts_from_this_processs_start():
    out = subprocess.run([sys.executable, "-c", "import time; time.sleep(0.3); "
                          "from ulpes_bringup.run import process_age_s; print(process_age_s())"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 0.3 <= float(out.stdout) < 30.0
    assert process_age_s() > 0.0


def test_timings_mark_once_in_order_and_say_what_the_graph_did_not_take():
    off = Timings(False)
    off.mark("step0")
    assert off.marks == {}
    on = Timings(True)
    for name in ("checked", "step0", "step0", "done"):
        on.mark(name)
        time.sleep(0.01)
    assert list(on.marks) == ["checked", "step0", "done"]
    assert on.marks["checked"] <= on.marks["step0"] < on.marks["done"]
    line = on.line(graph_wall=0.0)
    assert line.startswith("run_sim: timings") and "parameters checked" in line
    assert "step 0" in line and line.endswith(f"wall time {on.marks['done']:.2f}")


def test_exit_process_joins_threads_runs_atexit_and_flushes_first(tmp_path):
    script = textwrap.dedent(f"""
        import atexit, sys, threading, time
        from pathlib import Path
        from ulpes_bringup.processes import exit_process
        out = Path({str(tmp_path)!r})
        atexit.register(lambda: (out / "atexit").write_text("ran"))
        threading.Thread(target=lambda: (time.sleep(0.2),
                                         (out / "thread").write_text("done"))).start()
        sys.stdout.write("buffered, not yet flushed")
        exit_process(7)
        (out / "after").write_text("never")
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 7, res.stderr
    assert res.stdout == "buffered, not yet flushed"
    assert (tmp_path / "atexit").read_text() == "ran"
    assert (tmp_path / "thread").read_text() == "done"
    assert not (tmp_path / "after").exists()
