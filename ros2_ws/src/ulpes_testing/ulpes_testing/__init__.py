"""ulpes_testing: headless integration tests of your own control law or controller node on the
ULPES-Sim graph, as a pytest plugin. Public API (stable within a major version; see
``doc/testing.md``):

* fixtures (no import needed): ``ulpes_run``, ``ulpes_graph``, ``ulpes_domain``;
* :class:`Run` (a finished run), :class:`RunningRun`, :class:`Graph`, :class:`Domain`,
  :class:`GraphError`;
* assertions: :func:`assert_ok`, :func:`assert_in_funnels`, :func:`assert_below_limits`,
  :func:`assert_metrics_close`, :func:`assert_matches_golden` (``--ulpes-update-golden``),
  :func:`assert_same_steps` (two runs' per-step messages equal);
* several hosts on one machine: the ``ulpes_hosts`` fixture (:class:`Hosts`, network
  namespaces joined by a veth pair);
* :func:`processes_of` (the processes whose command line names a run folder).
"""
from .checks import (
    assert_below_limits,
    assert_in_funnels,
    assert_metrics_close,
    assert_ok,
    assert_same_steps,
)
from .domain import Domain
from .golden import GoldenWritten, assert_matches_golden
from .graph import Graph
from .netns import Hosts
from .runs import GraphError, Run, RunningRun, processes_of

#: The API's major version: names here change only with a new one (doc/testing.md).
API_VERSION = 1

__all__ = ["API_VERSION", "Domain", "GoldenWritten", "Graph", "GraphError", "Hosts", "Run",
           "RunningRun", "assert_below_limits", "assert_in_funnels", "assert_matches_golden",
           "assert_metrics_close", "assert_ok", "assert_same_steps", "processes_of"]
