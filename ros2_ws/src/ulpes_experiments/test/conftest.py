"""The repository's scenarios for the package's unit tests (found from this file's real path:
colcon's symlink install keeps the source tree's layout)."""
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[4]


@pytest.fixture
def scenarios_dir() -> Path:
    return REPO / "scenarios"
