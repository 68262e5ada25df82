"""The bootstrap is idempotent: with nothing changed a second run installs and rebuilds nothing."""
import os
import subprocess
import sys
import time

import pytest

from conftest import REPO

# Runs the bootstrap as a subprocess and rebuilds a package of the shared workspace: while its
# marker file exists every other script's bootstrap would start a build of its own, so these run
# alone (run_tests.py's last phase), never beside other tests.
pytestmark = [pytest.mark.integration, pytest.mark.serial]


def _run_bootstrap():
    env = {k: v for k, v in os.environ.items() if k != "ULPES_SIM_ENV"}
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "_bootstrap.py")], env=env,
                         capture_output=True, text=True, timeout=600)
    return out, time.monotonic() - t0


def _snapshot():
    install = REPO / "ros2_ws" / "install"
    files = [p for p in install.rglob("*") if p.is_file()]
    stamps = REPO / ".venv" / "ulpes-stamps"
    return ({str(p): p.stat().st_mtime_ns for p in files},
            {p.name: p.read_text() for p in stamps.glob("*") if p.is_file()},
            (REPO / ".venv" / "pyvenv.cfg").stat().st_mtime_ns)


def test_second_run_changes_nothing():
    first, _ = _run_bootstrap()  # whatever state we start in, this brings it up to date
    assert first.returncode == 0, first.stderr
    before = _snapshot()
    second, seconds = _run_bootstrap()
    assert second.returncode == 0, second.stderr
    assert "installing" not in second.stderr and "building" not in second.stderr, second.stderr
    assert _snapshot() == before
    assert seconds < 10, f"warm bootstrap took {seconds:.1f} s"


def test_changed_package_source_is_rebuilt(tmp_path):
    # A package nothing depends on: the rebuild (twice) is one package, not the workspace.
    marker = REPO / "ros2_ws" / "src" / "ulpes_experiments" / "resource" / "bootstrap-test-marker"
    try:
        marker.write_text(str(time.time()))
        out, _ = _run_bootstrap()
        assert out.returncode == 0, out.stderr
        assert "building ros2_ws: ulpes_experiments" in out.stderr, out.stderr
    finally:
        marker.unlink(missing_ok=True)
        out, _ = _run_bootstrap()
        assert out.returncode == 0, out.stderr
