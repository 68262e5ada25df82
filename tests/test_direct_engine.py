"""The direct engine (``ulpes_bringup.direct``) is held to the graph: for every shipped law, a
plug-in law, every shipped scenario (Case 3 with two seeds), a loop delay, the hand-over with
cycle ends, a diverging run, in both compositions (per-node for a subset), the bag of a direct
run has the graph's messages, topic by topic and stamp by stamp, bit for bit (per-node, as DDS
delivers them: padded with zeros to a multiple of 4 bytes), and the same metrics; a study gives
the same tables on both engines. The unit tests at the end need no ROS: the engine is
deterministic, refuses what it cannot make equal (real-time mode, a split graph) and imports no
rclpy.

Each case runs once per module (``ulpes_run``, one graph and one direct run of ~1 s sim), shared
by the message and the metrics test.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ulpes_common import topics

#: The graph's own plumbing and logs, which the direct engine does not publish.
NOT_REPRODUCED = (topics.ROSOUT, "/parameter_events", topics.RECORDER_READY)

USER_LAW = '''
from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws import ControlLaw, register_law


@register_law("direct_pd")
class DirectPd(ControlLaw):
    """A PD in the ultra-local model, written to the documented ControlLaw interface."""
    PARAMS = (ParamSpec("direct_pd.kp", 400.0, "stiffness", "1/s^2", 0.0, 1e9),
              ParamSpec("direct_pd.kd", 40.0, "damping", "1/s", 0.0, 1e9))

    def update(self, inputs):
        kp, kd = self.params["direct_pd.kp"], self.params["direct_pd.kd"]
        tau = [-(inputs.lumped_estimate[j] - inputs.reference_acceleration[j]
                 + kp * (inputs.exo_position[j] - inputs.reference_position[j])
                 + kd * (inputs.exo_velocity[j] - inputs.reference_velocity[j]))
               / self.context.alpha for j in range(self.joints)]
        return self.output(inputs, tau)
'''

#: Short cycles (k_d from 0.4 s) so that a 1.2 s run has cycle ends: CycleReport, the path's
#: republication and the hand-over's phase blend.
HANDOVER = ["outer_loop.handover.enabled=true", "outer_loop.handover.time=0.2",
            "outer_loop.task.k_min=0.3", "outer_loop.task.k_max=0.4"]

#: name -> ulpes_run arguments (1 s of sim time unless said).
CASES = {
    "case1-uptac": dict(scenario="case1", law="uptac"),
    "case1-tde_smc-delay2": dict(scenario="case1", law="tde_smc",
                                 sets=["plant.command.delay_steps=2"]),
    "case1-blf_smc": dict(scenario="case1", law="blf_smc"),
    "case1-blf_smc-per-node": dict(scenario="case1", law="blf_smc", composition="per-node"),
    "case2i-ipd": dict(scenario="case2i"),
    "case2ii-ipd": dict(scenario="case2ii"),
    "case3-seed1": dict(scenario="case3", seed=1),
    "case3-seed2-tde_smc-per-node": dict(scenario="case3", seed=2, law="tde_smc",
                                         composition="per-node"),
    "plug-in-law": dict(scenario="case1", law="direct_pd", sets=["inner_loop.direct_pd.kp=900"]),
    "handover": dict(scenario="case1", law="uptac", sets=HANDOVER, duration=1.2),
    "diverged": dict(scenario="case1", law="uptac", sets=["plant.physics.max_joint_speed=0.3"]),
}


class Pairs:
    """The graph's and the direct engine's run of each case, made when first asked for."""

    def __init__(self, ulpes_run, folder):
        self._run, self._folder, self._done = ulpes_run, folder, {}
        law_file = folder / "direct_pd.py"
        law_file.write_text(USER_LAW)
        self._law = f"inner_loop.laws.modules=['{law_file}']"

    def __getitem__(self, name: str):
        if name not in self._done:
            kw = dict(CASES[name])
            kw.setdefault("duration", 1.0)
            if kw.get("law") == "direct_pd":
                kw["sets"] = [self._law, *kw["sets"]]
            self._done[name] = tuple(
                self._run(**kw, out=self._folder / f"{name}-{engine}", engine=engine,
                          timeout=240)
                for engine in ("graph", "direct"))
        return self._done[name]


@pytest.fixture(scope="module")
def pairs(ulpes_run, tmp_path_factory):
    return Pairs(ulpes_run, tmp_path_factory.mktemp("direct_engine"))


def recorded(bag) -> dict[str, list[tuple[int, bytes]]]:
    """{topic: [(log time ns, CDR bytes)] in file order} of every topic the bag lists."""
    out = {name: [] for name in bag.topics}
    for topic, _type, t, data in bag.raw_messages():
        out[topic].append((t, data))
    return out


def plant_statuses(bag) -> list[tuple]:
    """/diagnostics as (stamp, name, level, message, hardware id, values) sorted: the three
    publishers' messages reach the recorder in any order. The plant's wall-clock counters are
    the machine's, not the run's."""
    from ulpes_bringup.direct import WALL_CLOCK_COUNTERS

    out = []
    for _, _, msg in bag.messages([topics.DIAGNOSTICS]):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for s in msg.status:
            values = tuple((kv.key, "*" if kv.key in WALL_CLOCK_COUNTERS else kv.value)
                           for kv in s.values)
            out.append((stamp, s.name, s.level, s.message, s.hardware_id, values))
    return sorted(out)


def _first_difference(a: list, b: list) -> str:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"message {i}: graph {x!r:.200} != direct {y!r:.200}"
    return f"{len(a)} messages in the graph's bag, {len(b)} in the direct one"


def over_dds(data: bytes) -> bytes:
    """A payload as a reader in another process receives it: DDS pads it with zeros to a
    multiple of 4 bytes (the one-process graph's recorder takes the bytes at the publisher)."""
    return data + b"\0" * (-len(data) % 4)


def assert_same_messages(graph_bag, direct_bag, per_node: bool = False) -> None:
    """Every topic of the graph's bag (but its logs and plumbing) with the same messages in the
    direct one: the same bytes (``per_node``: as received over DDS) in the same order, at the
    same log times for the stamped topics (a topic logged at the latest /clock depends on when
    the recorder took it: per-node)."""
    from ulpes_record.bag_sink import STAMP_LATEST_CLOCK, stamp_rule

    g, d = recorded(graph_bag), recorded(direct_bag)
    if per_node:
        d = {topic: [(t, over_dds(m)) for t, m in msgs] for topic, msgs in d.items()}
    for topic in NOT_REPRODUCED:
        g.pop(topic, None)
        assert not d.pop(topic, [])
    assert sorted(g) == sorted(d), "the bags list different topics"
    info = graph_bag.topics
    for topic in sorted(d):
        if topic == topics.DIAGNOSTICS:
            a, b = plant_statuses(graph_bag), plant_statuses(direct_bag)
        elif stamp_rule(info[topic].type, info[topic].definition) == STAMP_LATEST_CLOCK:
            a, b = [m for _, m in g[topic]], [m for _, m in d[topic]]
        else:
            a, b = g[topic], d[topic]
        assert a == b, f"{topic}: {_first_difference(a, b)}"


@pytest.mark.integration
@pytest.mark.parametrize("case", list(CASES))
def test_the_direct_engine_publishes_the_graphs_messages(pairs, case):
    graph, direct = pairs[case]
    assert graph.status == direct.status, (graph.output, direct.output)
    assert graph.exit_code == direct.exit_code
    assert_same_messages(graph.reader, direct.reader,
                         per_node=CASES[case].get("composition") == "per-node")


@pytest.mark.integration
@pytest.mark.parametrize("case", list(CASES))
def test_the_direct_engine_gives_the_graphs_metrics(pairs, case):
    graph, direct = pairs[case]
    assert direct.metrics and direct.metrics == graph.metrics
    for key in ("status", "recording_gaps", "diverged"):  # not the stalls: wall-clock facts
        assert direct.summary.get(key) == graph.summary.get(key), key


@pytest.mark.integration
def test_the_comparison_sees_another_seed(pairs):
    """The comparison is real: Case 3 with another seed draws other masses and noise."""
    graph, _ = pairs["case3-seed1"]
    _, other = pairs["case3-seed2-tde_smc-per-node"]
    with pytest.raises(AssertionError, match="patient/joint_states|inner/state|exo"):
        assert_same_messages(graph.reader, other.reader)


@pytest.mark.integration
def test_the_cases_cover_what_they_claim(pairs):
    """Every law, cycle ends with the hand-over, the delay, the divergence."""
    laws = {pairs[c][1].summary["law"] for c in CASES}
    assert {"uptac", "tde_smc", "blf_smc", "ipd", "direct_pd"} <= laws
    handover = pairs["handover"][1]
    assert handover.metrics["cycles"] >= 2
    assert pairs["diverged"][0].status == "diverged"
    delayed = pairs["case1-tde_smc-delay2"][1].columns(topics.INTERACTION)
    assert list(delayed["command_accepted"][:3]) == [False, False, True]


@pytest.mark.integration
def test_a_study_gives_the_same_tables_on_both_engines(tmp_path):
    """The Monte-Carlo of two Case-3 seeds, once on each engine (Ray tasks: the direct engine
    runs in the task's worker): the same statistics and tables."""
    from test_studies import _study

    res, tables = {}, {}
    for name in ("graph", "direct"):
        out = tmp_path / name
        code, log = _study("montecarlo.py", "--laws", "uptac", "--seeds", 2, "--duration", 1,
                           "--engine", name, "--out", out)
        assert code == 0, log
        res[name] = json.loads((out / "results.json").read_text())
        # what follows the line naming the command and its wall time: the tables
        tables[name] = (out / "results.md").read_text().split("\n")[3:]
    assert [r["summary"]["experiment"]["engine"] for r in res["direct"]["runs"]] == ["direct"] * 2
    assert res["direct"]["statistics"] == res["graph"]["statistics"]
    assert tables["direct"] == tables["graph"]
    for g, d in zip(res["graph"]["runs"], res["direct"]["runs"], strict=True):
        assert d["summary"]["metrics"] == g["summary"]["metrics"]
        assert d["summary"]["analysis"] == g["summary"]["analysis"]


# ----- the engine alone (no ROS) -------------------------------------------------------------
def _direct(tmp_path, name: str, *options: str) -> int:
    from ulpes_bringup import direct

    return direct.main(["--out", str(tmp_path / name), "--quiet", "--no-plots", *options])


def test_the_direct_engine_is_deterministic(tmp_path):
    from ulpes_record.bag_reader import Bag

    options = ("--scenario", "case3", "--duration", "0.2", "--seed", "4")
    assert _direct(tmp_path, "a", *options) == 0
    assert _direct(tmp_path, "b", *options) == 0
    assert _direct(tmp_path, "c", *options[:-1], "5") == 0
    a, b, c = (recorded(Bag(tmp_path / n / "bag")) for n in "abc")
    assert a == b
    assert a[topics.PATIENT_JOINT_STATES] != c[topics.PATIENT_JOINT_STATES]
    assert len(a[topics.CLOCK]) == 201


def assert_same_columns(bag, held) -> None:
    """A run held in memory (``RunColumns``) gives what its bag gives: the same topics (type,
    count, definition, QoS, time span) and, of every topic it holds, the same columns: names in
    order, dtypes and values (NaN where NaN)."""
    import numpy as np

    a, b = bag.topics, held.topics
    assert sorted(a) == sorted(b)
    for name in a:
        assert (a[name].type, a[name].count, a[name].definition, a[name].offered_qos_profiles) \
            == (b[name].type, b[name].count, b[name].definition, b[name].offered_qos_profiles), name
        assert bag.time_range_ns(name) == held.time_range_ns(name), name
    recorded, kept = bag.columns(), held.columns()
    assert {t for t, c in kept.items() if c} >= {*PER_STEP, topics.DIAGNOSTICS}
    for topic, cols in kept.items():
        if not cols:
            continue
        assert list(cols) == list(recorded[topic]), topic
        for field, column in recorded[topic].items():
            assert column.dtype == cols[field].dtype, (topic, field)
            same = (np.array_equal(column, cols[field], equal_nan=True)
                    if column.dtype.kind == "f" else np.array_equal(column, cols[field]))
            assert same, (topic, field)


#: The per-step topics (every field of each is held in memory).
PER_STEP = (topics.CLOCK, topics.EXO_JOINT_STATES, topics.PATIENT_JOINT_STATES,
            topics.INTERACTION, topics.TORQUE_COMMAND, topics.ASSIST_REFERENCE,
            topics.INNER_STATE)


@pytest.mark.parametrize("options", [
    ("--scenario", "case1", "--duration", "0.2"),
    ("--scenario", "case3", "--duration", "0.3", "--seed", "2", "--law", "tde_smc",
     "--set", "plant.command.delay_steps=2"),
    ("--scenario", "case1", "--duration", "1.2", *(x for h in HANDOVER for x in ("--set", h))),
    ("--scenario", "case1", "--duration", "1", "--set", "plant.physics.max_joint_speed=0.3"),
], ids=["case1", "case3-delay", "handover-cycles", "diverged"])
def test_without_a_recording_the_columns_are_the_recorded_runs(tmp_path, options):
    from ulpes_bringup import direct
    from ulpes_record.bag_reader import Bag

    code, _ = direct.run_folder(["--out", str(tmp_path / "recorded"), "--quiet", "--no-plots",
                                 *options])
    code_held, held = direct.run_folder(["--out", str(tmp_path / "held"), "--quiet",
                                         "--no-plots", "--no-record", *options])
    assert code == code_held
    recorded_, unrecorded = (json.loads((tmp_path / n / "summary.json").read_text())
                             for n in ("recorded", "held"))
    assert not (tmp_path / "held" / "bag").exists()
    assert unrecorded["metrics"] == recorded_["metrics"]
    assert unrecorded["status"] == recorded_["status"]
    assert_same_columns(Bag(tmp_path / "recorded" / "bag"), held)
    with pytest.raises(AttributeError, match="no bag file"):
        held.messages()


def test_a_warm_process_gives_each_run_what_a_fresh_one_gives(tmp_path):
    """A study's worker makes run after run in one process: no seed, parameter, law or funnel
    state passes from one run to the next, and a plug-in law of one run is not there for the
    next (a fresh process would refuse the law)."""
    from ulpes_bringup import direct

    law_file = tmp_path / "direct_pd.py"
    law_file.write_text(USER_LAW)

    def held(name, *options):
        code, cols = direct.run_folder(["--out", str(tmp_path / name), "--quiet", "--no-plots",
                                        "--no-record", "--duration", "0.3", *options])
        return code, cols

    seed1 = ("--scenario", "case3", "--seed", "1")
    code, first = held("first", *seed1)
    assert code == 0
    assert held("plug-in", "--scenario", "case1", "--law", "direct_pd", "--set",
                f"inner_loop.laws.modules=['{law_file}']", "--set",
                "inner_loop.direct_pd.kp=900")[0] == 0
    assert held("other", "--scenario", "case3", "--seed", "2", "--law", "blf_smc")[0] == 0
    code, again = held("again", *seed1)
    assert code == 0
    for topic in PER_STEP:
        a, b = first.columns([topic])[topic], again.columns([topic])[topic]
        assert list(a) == list(b) and all((a[k] == b[k]).all() for k in a), topic
    # What a fresh process makes of the same run: the same metrics.
    res = subprocess.run([sys.executable, "-m", "ulpes_bringup.direct", "--out",
                          str(tmp_path / "fresh"), "--quiet", "--no-plots", "--no-record",
                          "--duration", "0.3", *seed1], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    fresh, warm = (json.loads((tmp_path / n / "summary.json").read_text())["metrics"]
                   for n in ("fresh", "again"))
    assert fresh == warm
    # The plug-in law went with its run.
    assert held("leak", "--scenario", "case1", "--law", "direct_pd")[0] == 2


@pytest.mark.parametrize("options, reason", [
    (("--set", "plant.mode=realtime"), "plant.mode is realtime"),
    (("--nodes", "plant,recorder"), "leaves out outer_loop, inner_loop"),
    (("--join",), "leaves out plant"),
    (("--duration", "0"), "runs until it is stopped"),
])
def test_the_direct_engine_refuses_what_it_cannot_make_equal(tmp_path, capsys, options, reason):
    assert _direct(tmp_path, "refused", *options) == 2
    assert reason in capsys.readouterr().err
    assert not (tmp_path / "refused" / "bag").exists()


def test_real_time_mode_is_refused_by_the_engine_itself():
    from ulpes_bringup.direct import DirectGraph, Refused

    with pytest.raises(Refused, match="wall clock"):
        DirectGraph({"plant": {"mode": "realtime", "duration": 1.0}})


def test_the_direct_engine_runs_without_ros(tmp_path):
    """A pure module (docs/architecture.md): it imports nothing of ROS, and a run from a
    params.yaml loads no ROS module. (Checking a command line's parameters, as run_sim does,
    reads the nodes' declared ParamSpec tables from their modules, which import rclpy.)"""
    import ast

    from ulpes_bringup import direct

    tree = ast.parse(Path(direct.__file__).read_text())
    imported = {(n.module if isinstance(n, ast.ImportFrom) else a.name).split(".")[0]
                for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))
                for a in n.names if not isinstance(n, ast.ImportFrom) or n.module}
    assert not {m for m in imported if m in ("rclpy", "rcl_interfaces") or m.endswith("_msgs")}
    assert _direct(tmp_path, "checked", "--duration", "0.05") == 0  # its params.yaml
    code = (
        "import sys\n"
        "from ulpes_bringup import direct\n"
        "from ulpes_bringup.scenario import load_parameter_file\n"
        f"values = load_parameter_file({str(tmp_path / 'checked' / 'params.yaml')!r}).sections\n"
        f"out = direct.record(values, {str(tmp_path / 'bag')!r})\n"
        "assert out.code == 0 and out.steps == 50, (out.code, out.reason, out.steps)\n"
        "ros = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces')"
        " or m.split('.')[0].endswith('_msgs')]\n"
        "assert not ros, ros\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
