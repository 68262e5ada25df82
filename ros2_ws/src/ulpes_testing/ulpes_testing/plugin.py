"""The pytest plugin (entry point ``pytest11: ulpes``): fixtures ``ulpes_run``, ``ulpes_graph``,
``ulpes_domain``, ``ulpes_hosts``, the option ``--ulpes-update-golden`` and the ``integration``
marker.

Loaded in every pytest run inside the project's environment (``python3 scripts/run_tests.py``);
``-p no:ulpes`` turns it off. Importing it costs nothing: rclpy, the bag reader and the
workspace's packages are imported when a fixture is used.
"""
from __future__ import annotations

import pytest

from . import golden


def pytest_addoption(parser) -> None:
    group = parser.getgroup("ulpes", "ULPES-Sim graph tests (ulpes_testing)")
    group.addoption("--ulpes-update-golden", action="store_true", default=False,
                    help="rewrite the golden files of assert_matches_golden from this run "
                         "(after an intended change) instead of comparing with them")


def pytest_configure(config) -> None:
    golden.STATE["update"] = bool(config.getoption("--ulpes-update-golden", False))
    if not any(str(m).startswith("integration") for m in config.getini("markers")):
        config.addinivalue_line("markers", "integration: starts ROS 2 processes (own "
                                           "ROS_DOMAIN_ID, localhost discovery)")
    # rclpy in the test process (ulpes_graph's waits) imports lark, which imports sre_parse
    config.addinivalue_line("filterwarnings",
                            "ignore:module 'sre_:DeprecationWarning:lark.utils")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item) -> None:
    golden.STATE["test_file"] = str(item.path)
    _CURRENT["name"] = item.name


_CURRENT = {"name": "run"}


def pytest_collection_modifyitems(items) -> None:
    """Under ``pytest -n N --dist loadgroup`` keep the tests that share a module- or
    class-scoped fixture (a run several tests look at) on one worker, so the fixture runs once,
    not once per worker; every other test is spread freely. A test that already names an
    ``xdist_group`` keeps it."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or item.get_closest_marker("xdist_group"):
            continue
        shared = any(defs and defs[-1].scope in ("module", "class", "package")
                     for defs in info.name2fixturedefs.values())
        if shared:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@pytest.fixture(scope="session")
def ulpes_run(tmp_path_factory):
    """Run the graph to its end: ``run = ulpes_run(scenario="case1", law="uptac",
    duration=2, seed=0, params=[...], sets=[...], composition=None)`` -> ``ulpes_testing.Run``.

    Each call is one ``scripts/run_sim.py --quiet --no-plots`` in its own process group (it
    reserves its own ROS domain host-wide) into a new folder of the session's temporary
    directory named after the test; ``ulpes_run.start(...)`` returns at once with a
    ``RunningRun`` to watch. Session-scoped, so module fixtures can share a run; nothing is
    left running after a call, and teardown stops whatever a ``start`` left."""
    from .runs import RunFactory

    factory = RunFactory(tmp_path_factory.mktemp("ulpes_runs"), name=lambda: _CURRENT["name"])
    yield factory
    factory.close()


@pytest.fixture
def ulpes_graph(tmp_path):
    """A live graph of some nodes for an active test::

        with ulpes_graph(nodes=["plant", "recorder"], duration=1.0) as g:
            g.start_process([sys.executable, "my_controller.py"])
            g.wait_for_step(100)
            g.wait_for_end()
        assert_ok(g.run)

    See ``ulpes_testing.graph.Graph``. Teardown stops every graph and process still running."""
    from .graph import GraphFactory

    factory = GraphFactory(tmp_path)
    yield factory
    factory.close()


@pytest.fixture
def ulpes_domain():
    """A ROS domain reserved host-wide for this test (``ulpes_bringup.domains``), for anything
    else the test starts: ``.id`` and ``.env`` (an environment for child processes: the
    domain, localhost discovery, unbuffered logs). Released at teardown."""
    from .domain import reserve

    with reserve() as domain:
        yield domain


@pytest.fixture
def ulpes_hosts():
    """Two "hosts" on this machine: network namespaces ``a`` and ``b`` joined by a veth pair
    (``ulpes_testing.netns.Hosts``: ``hosts["a"].command(argv)``, ``.address``,
    ``hosts.link_down()``/``link_up()``). Skips, saying why, where namespaces cannot be made
    (not root, no ``ip``). Teardown kills whatever still runs in them and deletes them."""
    from .netns import Hosts, unavailable

    why = unavailable()
    if why:
        pytest.skip(f"no network namespaces here: {why}")
    with Hosts.create() as hosts:
        yield hosts
