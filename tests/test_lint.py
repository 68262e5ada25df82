"""The lint gate: ``ruff check`` (pinned in env/requirements.lock.txt, configured in ruff.toml)
finds nothing in the repository.

    python3 scripts/run_tests.py -m lint      # just this gate
    .venv/bin/ruff check .                    # the findings themselves (--fix for the safe ones)

``ruff format`` is not part of the gate (see ruff.toml).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RUFF = Path(sys.executable).with_name("ruff")

pytestmark = pytest.mark.lint


def _ruff(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    assert RUFF.is_file(), f"{RUFF} missing: ruff is pinned in env/requirements.lock.txt"
    return subprocess.run([str(RUFF), *args], cwd=REPO, input=stdin, capture_output=True,
                          text=True, timeout=120)


def test_ruff_check_finds_nothing():
    result = _ruff("check", "--output-format", "concise", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def _codes(path: str, source: str) -> set[str]:
    out = _ruff("check", "--output-format", "concise", "--stdin-filename", path, "-",
                stdin=source).stdout
    return {line.split()[1] for line in out.splitlines() if line.startswith(path)}


def test_the_configuration_is_the_one_in_effect():
    """Line length 100; missing docstrings count in the math modules only."""
    source = ('"""A module."""\n\n\ndef public(x):\n    return x + ' + "1 + " * 22 + "1\n")
    assert len(source.splitlines()[-1]) > 100
    math_module = "ros2_ws/src/ulpes_control/ulpes_control/funnels.py"
    assert _codes(math_module, source) == {"E501", "D103"}
    assert _codes("scripts/some_script.py", source) == {"E501"}
    assert _codes(math_module, source.replace(" + 1" * 5, "")) == {"D103"}
