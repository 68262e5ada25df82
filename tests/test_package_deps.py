"""Every ament_python package declares, with its rosdep key, each third-party module it imports.

A ROS user who builds the packages in their own workspace runs ``rosdep install --from-paths
src``; that installs only what ``package.xml`` names. Modules imported by the package's code
need ``exec_depend`` (or ``depend``); modules imported only by its ``test/`` folder may be a
``test_depend``. ``setup.py`` is build tooling (setuptools comes with the ament_python build type).
"""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from test_architecture import _imports

SRC = Path(__file__).resolve().parent.parent / "ros2_ws" / "src"

#: Python module -> rosdep key (ros/rosdistro rosdep/python.yaml). ``-pip`` keys install from
#: PyPI where rosdep has no system package. rosdep has no key for zstandard and lz4: the ``mcap``
#: package requires both, so ``mcap-ros2-support`` (which requires ``mcap``) brings them.
MODULE_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",  # property-based tests (ulpes_common's wire readers)
    "pybullet": "python3-pybullet-pip",
    "rosbags": "python3-rosbags-pip",
    "mcap": "mcap-ros2-support",
    "mcap_ros2": "mcap-ros2-support",
    "zstandard": "mcap-ros2-support",
    "lz4": "mcap-ros2-support",
    "ray": "python3-ray-pip",  # Ray core, the studies' engine (ulpes_experiments)
    "optuna": "python3-optuna-pip",  # the tuner's sampler (ulpes_experiments.tune)
    "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets",  # bench.py live's headless Foxglove client (ulpes_bench)
}

#: Modules imported only where their absence is handled (an ImportError with a message saying what
#: to install): not dependencies of the packages, so no rosdep key is declared for them.
OPTIONAL_MODULES = {
    "pandas": "Bag.to_pandas, for a user who has pandas",
    "pyarrow": "Parquet export, for a user who has pyarrow",
    "small_mcap": "bench_bag's anchor, installed by the bench into a side folder",
    "mcap_ros2_support_fast": "bench_bag's anchor, installed by the bench into a side folder",
}


def _ament_python_packages() -> list[Path]:
    return sorted(p.parent for p in SRC.glob("*/package.xml")
                  if ET.parse(p).getroot().findtext("export/build_type") == "ament_python")


def _declared(package_dir: Path) -> tuple[set[str], set[str]]:
    """(runtime keys, test keys) of a package.xml."""
    root = ET.parse(package_dir / "package.xml").getroot()
    runtime = {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}
    test = {e.text.strip() for e in root.iter("test_depend")}
    return runtime, test


def _imported_modules(files: list[Path]) -> set[str]:
    """Top-level names of the absolute imports in ``files`` (also those inside functions)."""
    return set().union(*(_imports(f) for f in files))


def _is_ros_package(name: str) -> bool:
    """A ROS package (workspace or the ROS wheels) whose Python module has its name."""
    if (SRC / name / "package.xml").is_file():
        return True
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        get_package_share_directory(name)
        return True
    except PackageNotFoundError:
        return False


def _required_keys(package_dir: Path, files: list[Path], local: set[str]) -> dict[str, str]:
    """rosdep key -> the module that needs it."""
    keys = {}
    for module in sorted(_imported_modules(files)):
        if (module in sys.stdlib_module_names or module in local or module == package_dir.name
                or module in OPTIONAL_MODULES):
            continue
        if module in MODULE_KEYS:
            keys[MODULE_KEYS[module]] = module
        elif _is_ros_package(module):
            keys[module] = module
        else:
            pytest.fail(f"{package_dir.name} imports '{module}': add its rosdep key to "
                        "MODULE_KEYS in tests/test_package_deps.py and to the package.xml")
    return keys


PACKAGES = _ament_python_packages()


def test_the_ament_python_packages_are_found():
    assert {p.name for p in PACKAGES} >= {"ulpes_common", "ulpes_sim", "ulpes_control",
                                          "ulpes_record", "ulpes_bringup"}


@pytest.mark.parametrize("package_dir", PACKAGES, ids=lambda p: p.name)
def test_runtime_imports_are_exec_dependencies(package_dir):
    runtime, _ = _declared(package_dir)
    code = sorted((package_dir / package_dir.name).rglob("*.py"))
    needed = _required_keys(package_dir, code, set())
    missing = {key: mod for key, mod in needed.items() if key not in runtime}
    assert not missing, (f"{package_dir.name}/package.xml lacks <exec_depend> for "
                         + ", ".join(f"{k} (import {m})" for k, m in missing.items()))


@pytest.mark.parametrize("package_dir", PACKAGES, ids=lambda p: p.name)
def test_test_imports_are_declared(package_dir):
    runtime, test = _declared(package_dir)
    tests = sorted((package_dir / "test").rglob("*.py")) if (package_dir / "test").is_dir() else []
    local = {f.stem for f in tests}  # helper modules of the test folder
    needed = _required_keys(package_dir, tests, local)
    missing = {key: mod for key, mod in needed.items() if key not in runtime | test}
    assert not missing, (f"{package_dir.name}/package.xml lacks <test_depend> for "
                         + ", ".join(f"{k} (import {m})" for k, m in missing.items()))


@pytest.mark.parametrize("package_dir", PACKAGES, ids=lambda p: p.name)
def test_every_declared_key_is_known(package_dir):
    """No typo'd key: each is a mapped third-party key or a ROS package name."""
    runtime, test = _declared(package_dir)
    third_party = set(MODULE_KEYS.values())
    unknown = [k for k in sorted(runtime | test) if k not in third_party and not _is_ros_package(k)]
    assert not unknown, f"{package_dir.name}/package.xml declares unknown keys {unknown}"
