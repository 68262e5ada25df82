"""The run summary, computed from a bag alone (no ROS, no other file): ``compute_metrics``.

Per-joint values are lists ``[shoulder, elbow]``; endpoint values ``[x, y]``. A quantity whose
topic is missing from the bag is ``None``. The result is JSON-serialisable and a function of
the graph's messages only: two runs with the same seed give equal dicts (wall-clock facts such
as the recorder's real-time factor are in ``Bag.recording_info``, /rosout and discovery traffic
are not counted).

Definitions (stamps are the messages' header stamps, sim time):

* ``mean_abs_tracking_error``: mean |e| of InnerLoopState.tracking_error over all steps;
  ``..._after_settling``: over steps with stamp >= t0 + T_d (t0: first InnerLoopState stamp,
  T_d: the inner loop's funnel settling time from the stored scenario, default 0.5 s);
* ``mean_abs_assist_torque_error``: mean |τ_da − τ_a|, AssistReference.assist_torque against
  Interaction.assist_torque of the same stamp;
* ``mean_abs_endpoint_error``: mean |P_d − P_p| in x and y, AssistReference.endpoint_desired
  against Interaction.endpoint of the same stamp;
* ``max_abs_motor_torque``: max |Interaction.motor_torque|;
  ``mean_abs_motor_torque_step_after_settling``: mean |τ_m(k) − τ_m(k−1)| per joint between
  consecutive interactions after T_d (N·m a step: how smooth the input is, the paper's claim
  that UPTAC's is the smoothest);
* ``funnel_violations_after_settling``: steps after T_d with InnerLoopState.funnel_violation;
  ``funnel_exits_after_settling``: steps after T_d with e outside (−funnel_lower, funnel_upper);
* ``deadline_misses``, ``rejected_commands``, ``steps``, ``saturation``: the plant's last
  /diagnostics status (``ulpes_sim: plant``); in real-time mode also ``realtime`` (see
  :data:`REALTIME_KEYS`);
* ``missing_steps``: per per-step topic, steps absent from the bag (late start or gaps): 0 when
  the recording is complete (see :func:`missing_steps`);
* ``message_counts``: per topic, its messages; of the per-step topics and those read above, the
  messages that decode (``Bag.decoded_counts``: the bag also holds, as they came, payloads an
  outside publisher sent that do not).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ulpes_common import topics as graph

from .bag_reader import Bag, open_bag
from .bag_sink import STAMP_LATEST_CLOCK, stamp_rule

JOINTS = ("shoulder", "elbow")
DEFAULT_SETTLING_TIME = 0.5
DEFAULT_TORQUE_LIMIT = (20.0, 10.0)
# Where the parameters live in the scenario file: (node, parameter), first found wins. Every one
# is a declared parameter (ulpes_bringup's tests check it); run_sim stores the complete set, so
# the defaults below only serve bags recorded without one.
SETTLING_TIME_PARAMETERS = (("inner_loop", "funnel.predefined_time"),)
TORQUE_LIMIT_PARAMETERS = (("plant", "exo.torque_limit"), ("inner_loop", "model.torque_limit"))
PLANT_STATUS = "plant"  # the plant's DiagnosticStatus is named "ulpes_sim: plant"
_DIAG_KEYS = ("steps", "deadline_misses", "rejected_commands", "saturation_shoulder",
              "saturation_elbow")

#: The plant's real-time-mode counters (plant_node): steps the pacer ran late, steps whose command
#: answered an older state and by how many steps (max, mean), steps with no command.
REALTIME_KEYS = ("late_steps", "stale_command_steps", "command_age_max", "command_age_mean",
                 "no_command_steps")

#: Left out of ``message_counts``: their counts depend on logging and discovery, not on the run
#: (``/ulpes/run/hosts``: run_sim's host announcements in a run split across hosts, every
#: 0.25 s wall; ``ulpes_bringup.hosts.HOSTS_TOPIC``, which ulpes_record cannot import).
UNSTEADY_TOPICS = (graph.ROSOUT, "/parameter_events", "/ulpes/recorder/ready", "/ulpes/run/hosts")

METRIC_TOPICS = (graph.INNER_STATE, graph.ASSIST_REFERENCE, graph.INTERACTION,
                 graph.CYCLE_REPORT)
#: Every topic :func:`compute_metrics` reads, in one ``Bag.columns`` call (one pass over the
#: file; the bag keeps the columns, so :func:`plant_diagnostics` after it reads nothing again).
SUMMARY_TOPICS = METRIC_TOPICS + (graph.DIAGNOSTICS,)


def _first_parameter(bag: Bag, candidates, default):
    for node, name in candidates:
        value = bag.parameter(node, name)
        if value is not None:
            return value
    return default


def settling_time(bag: Bag) -> float:
    """T_d from the stored scenario (see SETTLING_TIME_PARAMETERS), else 0.5 s."""
    try:
        return float(_first_parameter(bag, SETTLING_TIME_PARAMETERS, DEFAULT_SETTLING_TIME))
    except (TypeError, ValueError):
        return DEFAULT_SETTLING_TIME


def torque_limits(bag: Bag) -> tuple[float, float]:
    """μ_τ per joint from the stored scenario, else (20, 10) N·m."""
    value = _first_parameter(bag, TORQUE_LIMIT_PARAMETERS, DEFAULT_TORQUE_LIMIT)
    try:
        values = [float(v) for v in value]
        return (values[0], values[1])
    except (TypeError, ValueError, IndexError):
        return DEFAULT_TORQUE_LIMIT


def _number(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except (TypeError, ValueError):
            pass
    return text


def plant_diagnostics(bag: Bag, status: str = PLANT_STATUS) -> dict[str, Any] | None:
    """Key/values of the plant's last /diagnostics status (or the last whose name contains
    ``status``), numbers parsed; None if none.

    From the topic's columns (``status[i].values[j].key``, ...: a message with fewer entries
    than another has ``""`` there, so an entry with an empty key is not one)."""
    cols = bag.columns([graph.DIAGNOSTICS])[graph.DIAGNOSTICS]
    statuses = []  # per status index i: (its name column, [(key column, value column)])
    i = 0
    while f"status[{i}].name" in cols:
        pairs = []
        j = 0
        while f"status[{i}].values[{j}].key" in cols:
            pairs.append((cols[f"status[{i}].values[{j}].key"],
                          cols[f"status[{i}].values[{j}].value"]))
            j += 1
        statuses.append((cols[f"status[{i}].name"], pairs))
        i += 1
    n = len(cols.get("log_time", ()))
    for row in range(n - 1, -1, -1):  # the last message, the last plant status in it
        for names, pairs in reversed(statuses):
            if status in str(names[row]):
                return {str(k[row]): _number(str(v[row])) for k, v in pairs if str(k[row])}
    return None


#: The nodes whose raw readers count what does not decode, and their /diagnostics statuses.
UNDECODABLE_STATUSES = {"plant": "ulpes_sim: plant", "outer_loop": "ulpes_control: outer_loop",
                        "inner_loop": "ulpes_control: inner_loop"}


def undecodable_payloads(bag: Bag) -> dict[str, dict[str, int]]:
    """Per node, the payloads its raw readers dropped because they did not decode, per reason
    (``ulpes_common.wire.REASONS``): the node's last /diagnostics status, the recorder's /clock
    reads from the bag's recording info. Only the nodes that dropped any."""
    found = {}
    for node, status in UNDECODABLE_STATUSES.items():
        diag = plant_diagnostics(bag, status) or {}
        counts = {k.split(".", 1)[1]: v for k, v in diag.items()
                  if k.startswith("undecodable.") and v}
        if counts:
            found[node] = counts
    try:
        clock = json.loads(bag.recording_info.get("undecodable_clock") or "{}")
    except ValueError:
        clock = {}
    if any(clock.values()):
        found["recorder"] = {k: v for k, v in clock.items() if v}
    return found


def _joint_array(cols: dict, field: str) -> np.ndarray | None:
    names = [f"{field}[{j}]" for j in range(len(JOINTS))]
    if not cols or any(n not in cols for n in names):
        return None
    return np.column_stack([cols[n].astype(float) for n in names])


def _matched(a: dict, b: dict) -> tuple[np.ndarray, np.ndarray]:
    """Indices of equal header stamps in two topics' columns."""
    _, ia, ib = np.intersect1d(a["header.stamp"], b["header.stamp"], assume_unique=False,
                               return_indices=True)
    return ia, ib


def _mean_abs(x: np.ndarray | None) -> list[float] | None:
    if x is None or len(x) == 0:
        return None
    return [float(v) for v in np.mean(np.abs(x), axis=0)]


#: Topics with one message per simulation step (stamp = the step's sim time).
PER_STEP_TOPICS = (graph.CLOCK, graph.EXO_JOINT_STATES, graph.PATIENT_JOINT_STATES,
                   graph.INTERACTION, graph.TORQUE_COMMAND, graph.ASSIST_REFERENCE,
                   graph.INNER_STATE)


def missing_steps(bag: Bag, step: float | None) -> dict[str, int] | None:
    """Per per-step topic, steps absent from the bag: before its first message (counted from the
    earliest first message of all per-step topics) and between its first and last, from the log
    times alone (log time = the step's stamp). Of the messages that decode, and each log time
    once: a payload an outside publisher sent is in the bag as it came (``Bag.undecodable``),
    and one that decodes is logged at its topic's previous log time (``bag_sink``): neither adds
    a step, nor does a state published twice. Not counted: steps lost at the end."""
    if not step or step <= 0:
        return None
    cols = bag.columns(list(PER_STEP_TOPICS))
    times = {t: np.unique(c["log_time"]) for t, c in cols.items() if c}
    if not times:
        return None
    start = min(t[0] for t in times.values())
    return {topic: int(round((t[-1] - start) / step)) + 1 - len(t) for topic, t in times.items()}


#: The per-step topics the plant publishes once a step whatever the controllers do: what the
#: bag lacks of them, the recording lost.
PLANT_STEP_TOPICS = (graph.CLOCK, graph.EXO_JOINT_STATES, graph.PATIENT_JOINT_STATES,
                     graph.INTERACTION)


def recording_gaps(metrics: dict, steps: int | None = None) -> list[str]:
    """What a bag's summary (:func:`compute_metrics`) lacks of the plant's per-step topics, one
    phrase per topic (empty: complete): no message at all, steps missing between its first and
    last message, or, given the plant's step count ``steps``, fewer than ``steps`` messages (the
    end of the run not recorded: a recorder that fell behind and was stopped). The controllers'
    topics are not judged here: a controller that stops answering (real-time mode) is the run's
    matter, not the recording's."""
    counts = metrics.get("message_counts") or {}
    missing = metrics.get("missing_steps") or {}
    gaps = []
    for topic in PLANT_STEP_TOPICS:
        n = counts.get(topic) or 0
        if not n:
            gaps.append(f"{topic}: no message")
        elif missing.get(topic):
            gaps.append(f"{topic}: {missing[topic]} steps missing")
        elif steps is not None and n < steps:
            gaps.append(f"{topic}: {n} of {steps} steps")
    return gaps


def _clean(value):
    """JSON-safe: numpy scalars to Python, NaN/inf to None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def compute_metrics(bag_path: str | Path | Bag) -> dict[str, Any]:
    """The run summary of one bag (see module docstring); JSON-serialisable."""
    bag = open_bag(bag_path)
    cols = bag.columns(list(SUMMARY_TOPICS))
    inner, ref, inter, cycle = (cols[t] for t in METRIC_TOPICS)
    t_d = settling_time(bag)
    run = bag.run_info

    clock_span = bag.time_range_ns(graph.CLOCK)
    duration = ((clock_span[1] - clock_span[0]) / 1e9 if clock_span else bag.duration_s)
    try:  # only what the run stated: the recorder's own wall-clock figure would vary run to run
        rtf = float(run["real_time_factor"])
    except (KeyError, TypeError, ValueError):
        rtf = None

    m: dict[str, Any] = {
        "scenario": str(run.get("scenario") or run.get("scenario_name") or ""),
        "law": str(run.get("law") or (inner["law"][0] if inner.get("law") is not None
                                      and len(inner["law"]) else "")),
        "duration": duration,
        "real_time_factor": rtf,
        "settling_time": t_d,
        "complete_recording": not bag.truncated,
    }

    # Inner loop: tracking error and funnels.
    err = _joint_array(inner, "tracking_error")
    if err is not None and len(err):
        stamps = inner["header.stamp"]
        after = stamps >= stamps[0] + t_d - 1e-12
        lower = _joint_array(inner, "funnel_lower")
        upper = _joint_array(inner, "funnel_upper")
        violation = _joint_array(inner, "funnel_violation")
        e_after = err[after]
        m["mean_abs_tracking_error"] = _mean_abs(err)
        m["mean_abs_tracking_error_after_settling"] = _mean_abs(e_after)
        m["max_abs_tracking_error_after_settling"] = (
            [float(v) for v in np.max(np.abs(e_after), axis=0)] if len(e_after) else None)
        m["funnel_violations_after_settling"] = (
            None if violation is None else [int(v) for v in (violation[after] > 0.5).sum(axis=0)])
        if lower is not None and upper is not None:
            outside = (e_after <= -lower[after]) | (e_after >= upper[after])
            m["funnel_exits_after_settling"] = [int(v) for v in outside.sum(axis=0)]
        else:
            m["funnel_exits_after_settling"] = None
        m["inner_loop_steps"] = int(len(err))
    else:
        for key in ("mean_abs_tracking_error", "mean_abs_tracking_error_after_settling",
                    "max_abs_tracking_error_after_settling", "funnel_violations_after_settling",
                    "funnel_exits_after_settling", "inner_loop_steps"):
            m[key] = None

    # Outer loop against the plant, matched by stamp.
    if ref and inter:
        ia, ib = _matched(ref, inter)
        tau_da, tau_a = _joint_array(ref, "assist_torque"), _joint_array(inter, "assist_torque")
        m["mean_abs_assist_torque_error"] = (
            _mean_abs(tau_da[ia] - tau_a[ib]) if tau_da is not None and tau_a is not None
            else None)
        pd = np.column_stack([ref["endpoint_desired.x"], ref["endpoint_desired.y"]])
        pp = np.column_stack([inter["endpoint.x"], inter["endpoint.y"]])
        m["mean_abs_endpoint_error"] = _mean_abs(pd[ia] - pp[ib])
        m["matched_steps"] = int(len(ia))
    else:
        m["mean_abs_assist_torque_error"] = m["mean_abs_endpoint_error"] = None
        m["matched_steps"] = None

    tau_m = _joint_array(inter, "motor_torque")
    m["max_abs_motor_torque"] = (None if tau_m is None or not len(tau_m)
                                 else [float(v) for v in np.max(np.abs(tau_m), axis=0)])
    m["mean_abs_motor_torque_step_after_settling"] = None
    if tau_m is not None and len(tau_m) > 2:
        t_inter = inter["header.stamp"]
        tau_after = tau_m[t_inter >= t_inter[0] + t_d - 1e-12]
        if len(tau_after) > 1:
            m["mean_abs_motor_torque_step_after_settling"] = _mean_abs(np.diff(tau_after, axis=0))
    m["torque_limit"] = list(torque_limits(bag))
    if inter and "command_accepted" in inter:
        m["commands_not_accepted"] = int((~inter["command_accepted"].astype(bool)).sum())
    else:
        m["commands_not_accepted"] = None

    m["cycle_durations"] = ([float(v) for v in cycle["duration"]] if cycle else [])
    m["cycles"] = len(m["cycle_durations"])

    diag = plant_diagnostics(bag)
    for key in ("steps", "deadline_misses", "rejected_commands"):
        m[key] = None if diag is None else diag.get(key)
    if diag is not None and "late_steps" in diag:  # real-time mode: what pacing cost
        m["realtime"] = {k: diag.get(k) for k in REALTIME_KEYS}
    m["saturation"] = (None if diag is None or "saturation_shoulder" not in diag
                       else [diag.get("saturation_shoulder"), diag.get("saturation_elbow")])
    # A recorder that fell behind loses messages silently (publishers keep the last 1000):
    # this says whether the per-step topics above are complete.
    step = None
    # The plant's interaction first: it has every step in both modes (a real-time controller
    # answers only the newest state it holds, so its topics may skip steps).
    for cols_ in (inter, inner, ref):
        if cols_ and len(cols_["header.stamp"]) > 2:
            step = float(np.median(np.diff(cols_["header.stamp"])))
            break
    # What decodes: payloads an outside publisher sent are in the bag (as they came), not steps.
    counts = bag.decoded_counts(PER_STEP_TOPICS)
    m["missing_steps"] = missing_steps(bag, step)
    m["message_counts"] = {name: n for name, n in sorted(counts.items())
                           if name not in UNSTEADY_TOPICS}
    # When each stamped topic's recording began (its first header stamp, sim time): 0 for the
    # graph's own per-step topics; later for a topic found by discovery (a client's), whose
    # earlier messages are not in the bag. A topic without a stamp is logged at the latest
    # /clock on arrival, which depends on timing: it is left out.
    m["first_stamps"] = {}
    for name, info in sorted(bag.topics.items()):
        span = bag.time_range_ns(name) if name not in UNSTEADY_TOPICS else None
        if span and stamp_rule(info.type, info.definition) != STAMP_LATEST_CLOCK:
            m["first_stamps"][name] = span[0] * 1e-9
    return _clean(m)


def format_metrics(m: dict[str, Any]) -> str:
    """Human-readable lines (inspect_bag.py metrics)."""
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, dict):
            return json.dumps(v)
        return str(v)
    width = max(len(k) for k in m)
    return "\n".join(f"{k:{width}s}  {fmt(v)}" for k, v in m.items())
