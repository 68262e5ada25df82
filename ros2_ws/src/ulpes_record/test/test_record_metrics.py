"""Metrics and plots on a synthetic bag whose contents are known: the expected numbers are
computed here from the generating arrays, independently of bag_reader/metrics."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from record_synth import Messages, stamp
from ulpes_record.bag_writer import write_messages
from ulpes_record.metrics import compute_metrics
from ulpes_record.plots import KINDS, overlay_plots, write_plots

REPO = Path(__file__).resolve().parents[4]
T = {"clock": "rosgraph_msgs/msg/Clock", "state": "ulpes_msgs/msg/InnerLoopState",
     "ref": "ulpes_msgs/msg/AssistReference", "inter": "ulpes_msgs/msg/Interaction",
     "cycle": "ulpes_msgs/msg/CycleReport", "diag": "diagnostic_msgs/msg/DiagnosticArray",
     "joints": "sensor_msgs/msg/JointState"}
N = 2001          # steps 0 .. 2 s at 1 ms
T_D = 0.8         # stored as inner_loop funnel.predefined_time
SCENARIO = """\
/**:
  ros__parameters:
    use_sim_time: true
inner_loop:
  ros__parameters:
    law: tde_smc
    funnel:
      predefined_time: 0.8
plant:
  ros__parameters:
    exo.torque_limit: [15.0, 7.0]
"""


def _synthetic(msgs: Messages, law: str = "tde_smc", scale: float = 1.0):
    """Rows for write_messages plus the arrays they were made from."""
    t = np.arange(N) / 1000.0
    e = np.column_stack([0.02 * np.sin(7 * t), -0.004 * np.cos(3 * t)]) * scale
    lower = np.column_stack([0.02 - 0.005 * t, np.full(N, 0.004)])
    upper = np.column_stack([np.full(N, 0.015), 0.003 + 0.0005 * t])
    viol = np.column_stack([np.arange(N) % 97 == 0, np.arange(N) % 101 == 0])
    tau_da = np.column_stack([np.sin(t), 0.5 * np.cos(t)])
    pd = np.column_stack([0.35 + 0.15 * np.cos(t), 0.15 * np.sin(t)])
    has_inter = np.arange(N) % 10 != 3            # the plant "missed" every tenth step
    tau_a = tau_da + np.column_stack([0.01 * (np.arange(N) % 5), -0.02 * np.ones(N)]) * scale
    pp = pd + np.column_stack([0.001 * np.sin(11 * t), -0.002 * np.ones(N)]) * scale
    tau_m = np.column_stack([14.0 * np.sin(5 * t), -6.5 * np.cos(2 * t)])
    k_m = 0.5 + 0.1 * t
    rows = []
    for k in range(N):
        ns = k * 1_000_000
        st = stamp(t[k])
        rows.append(("/clock", T["clock"], ns, msgs.cdr(T["clock"], clock=st)))
        rows.append(("/ulpes/exo/joint_states", T["joints"], ns, msgs.cdr(
            T["joints"], header={"stamp": st}, name=["exo_shoulder", "exo_elbow"],
            position=[0.1 * t[k], 0.2 * t[k]])))
        rows.append(("/ulpes/outer/assist_reference", T["ref"], ns, msgs.cdr(
            T["ref"], header={"stamp": st}, assist_torque=list(tau_da[k]),
            endpoint_desired={"x": pd[k, 0], "y": pd[k, 1]})))
        if has_inter[k]:
            rows.append(("/ulpes/plant/interaction", T["inter"], ns, msgs.cdr(
                T["inter"], header={"stamp": st}, assist_torque=list(tau_a[k]),
                endpoint={"x": pp[k, 0], "y": pp[k, 1]}, motor_torque=list(tau_m[k]),
                movement_capability=k_m[k], command_accepted=k != 7)))
        rows.append(("/ulpes/inner/state", T["state"], ns, msgs.cdr(
            T["state"], header={"stamp": st}, law=law, tracking_error=list(e[k]),
            reference_position=[0.1 * t[k], 0.2 * t[k]], funnel_lower=list(lower[k]),
            funnel_upper=list(upper[k]), funnel_violation=[bool(v) for v in viol[k]])))
        if k in (1000, 2000):
            values = {"steps": str(k), "deadline_misses": "0" if k == 1000 else "3",
                      "rejected_commands": "0" if k == 1000 else "1",
                      "saturation_shoulder": "5", "saturation_elbow": "0", "sim_time": "2.000"}
            status = [{"name": "ulpes_sim: plant",
                       "values": [{"key": a, "value": b} for a, b in values.items()]}]
            if k == 2000:
                status.append({"name": "something else", "values": [
                    {"key": "deadline_misses", "value": "99"}]})
            rows.append(("/diagnostics", T["diag"], ns, msgs.cdr(
                T["diag"], header={"stamp": st}, status=status)))
        if k in (900, 1800):
            rows.append(("/ulpes/outer/cycle", T["cycle"], ns, msgs.cdr(
                T["cycle"], header={"stamp": st}, cycle=k // 900 - 1,
                start_time=0.0 if k == 900 else 0.9, duration=6.0 if k == 900 else 5.25,
                next_duration=5.25 if k == 900 else 4.5)))
    # A reference the plant never answered (stamp absent from Interaction): not matched.
    rows.append(("/ulpes/outer/assist_reference", T["ref"], 5_000_000_000, msgs.cdr(
        T["ref"], header={"stamp": stamp(5.0)}, assist_torque=[100.0, 100.0])))
    arrays = dict(t=t, e=e, lower=lower, upper=upper, viol=viol, tau_da=tau_da, pd=pd,
                  has_inter=has_inter, tau_a=tau_a, pp=pp, tau_m=tau_m)
    return rows, arrays


def _write(folder: Path, msgs, law="tde_smc", scale=1.0, run_info=None):
    rows, arrays = _synthetic(msgs, law, scale)
    info = run_info if run_info is not None else {
        "scenario": "synthetic", "law": law, "seed": 4, "real_time_factor": 2.5}
    run = {"scenario_name": "synthetic", "run_info": json.dumps(info)}
    write_messages(folder, rows, run_metadata={"ulpes_sim.run": run},
                   attachments=[("scenario.yaml", SCENARIO.encode(), "application/yaml")],
                   chunk_size=64 * 1024)
    return rows, arrays


@pytest.fixture(scope="module")
def msgs():
    return Messages(*T.values())


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory, msgs):
    folder = tmp_path_factory.mktemp("metrics") / "synthetic"
    rows, arrays = _write(folder, msgs)
    return folder, rows, arrays


def test_metrics_equal_independently_computed_values(synthetic_bag):
    folder, rows, a = synthetic_bag
    m = compute_metrics(folder)
    json.dumps(m)  # JSON-serialisable
    after = a["t"] >= T_D
    e_after = a["e"][after]
    expected = {
        "mean_abs_tracking_error": np.abs(a["e"]).mean(axis=0),
        "mean_abs_tracking_error_after_settling": np.abs(e_after).mean(axis=0),
        "mean_abs_assist_torque_error": np.abs(a["tau_da"] - a["tau_a"])[a["has_inter"]]
        .mean(axis=0),
        "mean_abs_endpoint_error": np.abs(a["pd"] - a["pp"])[a["has_inter"]].mean(axis=0),
        "max_abs_motor_torque": np.abs(a["tau_m"][a["has_inter"]]).max(axis=0),
        # between consecutive recorded messages after T_d (the interaction's own first stamp)
        "mean_abs_motor_torque_step_after_settling": np.abs(np.diff(
            a["tau_m"][a["has_inter"] & (a["t"] >= a["t"][a["has_inter"]][0] + T_D)],
            axis=0)).mean(axis=0),
    }
    for key, value in expected.items():
        np.testing.assert_allclose(m[key], value, rtol=1e-12, err_msg=key)
    outside = (e_after <= -a["lower"][after]) | (e_after >= a["upper"][after])
    assert m["funnel_exits_after_settling"] == [int(v) for v in outside.sum(axis=0)]
    assert min(m["funnel_exits_after_settling"]) > 0  # the synthetic error leaves both funnels
    assert m["funnel_violations_after_settling"] == [
        int(v) for v in a["viol"][after].sum(axis=0)]
    assert m["settling_time"] == T_D
    assert m["duration"] == 2.0 and m["real_time_factor"] == 2.5
    assert m["cycle_durations"] == [6.0, 5.25] and m["cycles"] == 2
    assert (m["deadline_misses"], m["rejected_commands"], m["steps"]) == (3, 1, 2000)
    assert m["saturation"] == [5, 0]
    assert m["torque_limit"] == [15.0, 7.0]
    assert m["matched_steps"] == int(a["has_inter"].sum())
    assert m["commands_not_accepted"] == 1
    assert m["law"] == "tde_smc" and m["scenario"] == "synthetic"
    assert m["message_counts"]["/ulpes/plant/interaction"] == int(a["has_inter"].sum())
    assert m["message_counts"]["/ulpes/outer/assist_reference"] == N + 1
    assert m["complete_recording"] is True
    assert m["missing_steps"] == {  # the lone reference at 5 s leaves 2.999 s of steps out
        "/clock": 0, "/ulpes/exo/joint_states": 0, "/ulpes/inner/state": 0,
        "/ulpes/outer/assist_reference": 2999,
        "/ulpes/plant/interaction": int((~a["has_inter"]).sum())}


def test_metrics_do_not_depend_on_logging_or_wall_time(tmp_path, msgs):
    """Same graph messages, different /rosout traffic and recorder wall-clock figures."""
    rows, _ = _synthetic(msgs)
    log = Messages("rcl_interfaces/msg/Log")
    results = []
    for i, (n_logs, rtf) in enumerate(((3, "0.71"), (11, "1.93"))):
        extra = [("/rosout", "rcl_interfaces/msg/Log", k * 1_000_000,
                  log.cdr("rcl_interfaces/msg/Log", msg=f"line {k}")) for k in range(n_logs)]
        write_messages(tmp_path / f"run{i}", extra + rows, run_metadata={
            "ulpes_sim.run": {"scenario_name": "s", "run_info": json.dumps({"law": "ipd"})},
            "ulpes_sim.recording": {"real_time_factor": rtf}})
        results.append(compute_metrics(tmp_path / f"run{i}"))
    assert results[0] == results[1]
    assert results[0]["real_time_factor"] is None and "/rosout" not in results[0]["message_counts"]


def test_missing_steps_counts_a_late_start_and_gaps(tmp_path, msgs):
    rows, _ = _synthetic(msgs)
    # The recorder matched the plant 0.3 s late and lost a burst of 25 steps of /clock later.
    kept = [r for r in rows if not (r[0] in ("/clock", "/ulpes/plant/interaction")
                                    and r[2] < 300_000_000)
            and not (r[0] == "/clock" and 1_000_000_000 <= r[2] < 1_025_000_000)]
    write_messages(tmp_path / "late", kept)
    m = compute_metrics(tmp_path / "late")
    inter_expected = sum(1 for k in range(300, N) if k % 10 == 3) + 300
    assert m["missing_steps"]["/clock"] == 300 + 25
    assert m["missing_steps"]["/ulpes/plant/interaction"] == inter_expected
    assert m["missing_steps"]["/ulpes/inner/state"] == 0


def test_metrics_of_a_bag_without_control_topics_are_null(tmp_path, msgs):
    rows = [("/clock", T["clock"], k * 1_000_000, msgs.cdr(T["clock"], clock=stamp(k / 1000)))
            for k in range(11)]
    write_messages(tmp_path / "clock_only", rows)
    m = compute_metrics(tmp_path / "clock_only")
    assert m["duration"] == 0.01
    for key in ("mean_abs_tracking_error", "mean_abs_assist_torque_error",
                "mean_abs_endpoint_error", "max_abs_motor_torque", "deadline_misses",
                "real_time_factor", "funnel_violations_after_settling"):
        assert m[key] is None, key
    assert m["settling_time"] == 0.5 and m["torque_limit"] == [20.0, 10.0]  # defaults
    assert m["cycle_durations"] == []


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_overlay_plots_of_two_laws(synthetic_bag, tmp_path, msgs):
    folder, _rows, _a = synthetic_bag
    other = tmp_path / "other"
    _write(other, msgs, law="ipd", scale=3.0)
    overlays = overlay_plots({"TDE-SMC": folder, "iPD": other}, tmp_path / "overlay")
    assert [f.stem for f in overlays] == [f"overlay_{k}" for k in KINDS]
    assert all(_is_png(f) for f in overlays)


def test_plots_skip_figures_whose_topics_are_missing(tmp_path, msgs):
    rows, _ = _synthetic(msgs)
    only_inner = [r for r in rows if r[0] in ("/clock", "/ulpes/inner/state")]
    write_messages(tmp_path / "inner_only", only_inner)
    files = write_plots(tmp_path / "inner_only", tmp_path / "p")
    assert [f.stem for f in files] == ["b_tracking"]


def test_inspect_bag_cli_on_a_copied_bag(synthetic_bag, tmp_path):
    """info / metrics / export / plot, run as a user would, with no ROS graph."""
    import shutil
    folder, _rows, a = synthetic_bag
    copy = tmp_path / "copied_bag"
    shutil.copytree(folder, copy)  # renamed folder: found through metadata.yaml
    script = [sys.executable, str(REPO / "scripts" / "inspect_bag.py")]

    def run(*args):
        out = subprocess.run(script + list(args), capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        return out.stdout

    info = run("info", str(copy))
    assert "/ulpes/inner/state" in info and "ulpes_msgs/msg/InnerLoopState" in info
    assert "synthetic" in info and "2001" in info
    metrics = json.loads(run("metrics", str(copy), "--json"))
    assert metrics["cycle_durations"] == [6.0, 5.25]
    csv = tmp_path / "state.csv"
    run("export", str(copy), "--topic", "/ulpes/inner/state", "--out", str(csv))
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["log_time", "header.stamp", "header.frame_id"]
    assert "tracking_error[1]" in header and len(lines) == N + 1
    col = header.index("tracking_error[0]")
    assert math.isclose(float(lines[101].split(",")[col]), a["e"][100, 0], rel_tol=1e-15)
    plots = run("plot", str(copy), "--out", str(tmp_path / "figs"))  # write_plots
    files = [Path(line) for line in plots.split()]
    assert [f.stem for f in files] == list(KINDS) and all(_is_png(f) for f in files)


def test_recording_gaps_names_what_the_bag_lost_of_the_plants_topics():
    from ulpes_record.metrics import PLANT_STEP_TOPICS, recording_gaps

    complete = {"message_counts": {t: 1001 for t in PLANT_STEP_TOPICS},
                "missing_steps": {t: 0 for t in PLANT_STEP_TOPICS}}
    assert recording_gaps(complete, 1000) == []
    assert recording_gaps(complete) == []
    short = {"message_counts": dict(complete["message_counts"], **{"/clock": 320}),
             "missing_steps": dict(complete["missing_steps"], **{"/ulpes/plant/interaction": 4})}
    assert recording_gaps(short, 1000) == ["/clock: 320 of 1000 steps",
                                           "/ulpes/plant/interaction: 4 steps missing"]
    assert recording_gaps(short) == ["/ulpes/plant/interaction: 4 steps missing"]
    # A controller that never answered is not the recording's loss; a plant topic absent is.
    del short["message_counts"]["/ulpes/exo/joint_states"]
    assert "/ulpes/exo/joint_states: no message" in recording_gaps(short)
    assert recording_gaps({}, 10) == [f"{t}: no message" for t in PLANT_STEP_TOPICS]


#: compute_metrics of the synthetic bag, every value as the code gave it before the reader and
#: the summary were made faster (issue 30): a faster read must give the same digits.
METRICS_GOLDEN = Path(__file__).with_name("metrics_golden.json")


def test_metrics_of_the_synthetic_bag_are_pinned_digit_for_digit(synthetic_bag):
    folder, _rows, _a = synthetic_bag
    got = json.loads(json.dumps(compute_metrics(folder)))
    pinned = json.loads(METRICS_GOLDEN.read_text())
    differing = {k: (pinned.get(k), got.get(k)) for k in pinned.keys() | got.keys()
                 if pinned.get(k) != got.get(k)}
    assert not differing, f"metrics (pinned, got) that changed: {differing}"


if __name__ == "__main__":
    # Regenerate the golden file after an intended change of a metric, in the venv with the
    # workspace sourced: python ros2_ws/src/ulpes_record/test/test_record_metrics.py
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        _write(Path(tmp) / "synthetic", Messages(*T.values()))
        METRICS_GOLDEN.write_text(json.dumps(compute_metrics(Path(tmp) / "synthetic"),
                                             indent=1, sort_keys=True) + "\n")
    print(f"wrote {METRICS_GOLDEN}")
