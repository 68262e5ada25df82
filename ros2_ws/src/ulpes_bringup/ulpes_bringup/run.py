"""run_sim: start the graph for one scenario, record it, print and save a summary.

The front end ``scripts/run_sim.py`` sets up the environment and calls :func:`main`.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

from ulpes_bringup import domains, hosts
from ulpes_bringup.nodes import (
    COMPOSITIONS,
    DEFAULT_COMPOSITION,
    GRAPH_NODES,
    GRAPH_PROCESS,
    NODE_ORDER,
    RECORDER_IN_GRAPH,
    node_command,
    process_plan,
)
from ulpes_bringup.processes import NodeProcess, group_cpu_s, stop_all


class Progress:
    """One status line: a bar, simulated time, real-time factor."""

    def __init__(self, duration: float | None, enabled: bool):
        self.duration, self.enabled = duration, enabled
        self.sim_time = 0.0
        self.t_start: float | None = None
        self._last_len = 0
        self._last_tenth = -1
        self._tty = sys.stderr.isatty()

    def start(self) -> None:
        """The plant published step 0: the real-time factor counts from here."""
        self.t_start = time.monotonic()

    def update(self, sim_time: float) -> None:
        if self.t_start is None:
            self.start()
        self.sim_time = sim_time
        if not self.enabled:
            return
        wall = time.monotonic() - self.t_start
        rtf = sim_time / wall if wall > 0 else 0.0
        if self.duration:
            frac = min(1.0, sim_time / self.duration)
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            text = f"[{bar}] {sim_time:6.1f}/{self.duration:g} s sim  RTF {rtf:4.2f}  " \
                   f"wall {wall:5.1f} s"
        else:
            text = f"{sim_time:8.1f} s sim  RTF {rtf:4.2f}  wall {wall:5.1f} s"
        if not self._tty:  # a log file: one line per tenth of the run, no carriage returns
            tenth = int(10 * sim_time / self.duration) if self.duration else int(sim_time / 10)
            if tenth != self._last_tenth:
                self._last_tenth = tenth
                sys.stderr.write(text + "\n")
            return
        sys.stderr.write("\r" + text.ljust(self._last_len))
        sys.stderr.flush()
        self._last_len = len(text)

    def close(self) -> None:
        if self.enabled and self._last_len:
            sys.stderr.write("\n")


class Timings:
    """Wall-clock marks of one run_sim (``--timings``), in seconds since the command started.

    The command's start is this process's start (``/proc/self/stat``, 10 ms ticks): the
    bootstrap re-executes ``python3 scripts/run_sim.py`` in the same process, so its set-up
    counts too. Disabled, ``mark`` does nothing."""

    #: (mark, what it says) in the order of a run
    MARKS = (("checked", "parameters checked"), ("graph_started", "graph started"),
             ("step0", "step 0"), ("last_step", "last step"),
             ("graph_stopped", "graph stopped"), ("metrics", "metrics"),
             ("plots", "figures"), ("done", "done"))

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.marks: dict[str, float] = {}
        self._t0 = time.monotonic() - process_age_s()

    def mark(self, name: str) -> None:
        if self.enabled and name not in self.marks:
            self.marks[name] = round(time.monotonic() - self._t0, 3)

    def line(self, graph_wall: float | None) -> str:
        parts = [f"{label} {self.marks[name]:.2f}" for name, label in self.MARKS
                 if name in self.marks]
        text = "run_sim: timings [s since the command started]: " + ", ".join(parts)
        if graph_wall is not None and "done" in self.marks:
            text += f"; whole minus the graph's wall time {self.marks['done'] - graph_wall:.2f}"
        return text


def process_age_s() -> float:
    """Seconds since this process started (0.0 where /proc cannot say)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        return max(0.0, time.clock_gettime(time.CLOCK_BOOTTIME)
                   - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def registered_laws() -> tuple[str, ...]:
    """Every law --law accepts: the built-in ones and those of installed plug-ins (entry-point
    group ``ulpes_control.laws``); a scenario's ``inner_loop.laws.modules`` adds its own."""
    from ulpes_control.laws import available_laws, load_laws
    load_laws()
    return available_laws()


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description="Run the ULPES-Sim graph for one scenario, record it to MCAP, print and save "
                    "a summary.", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Parameters are layered: --scenario, then each --params file, then --law/"
               "--duration/--seed/--gui, then each --set; every parameter left out takes its "
               "node's declared default. All of it is checked before anything starts (exit "
               "status 2 on an error).")
    ap.add_argument("--scenario", default="case1",
                    help="case1|case2i|case2ii|case3 or a ROS 2 parameter YAML with a section per "
                         "node; a partial file is completed with the nodes' defaults (default: "
                         "case1)")
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="partial parameter file overlaid on the scenario (repeatable, later "
                         "wins)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    dest="sets", help="one parameter, value read as YAML, e.g. "
                    "plant.exo.armature=[0.5,0.5] (repeatable, applied last)")
    ap.add_argument("--law", default=None, metavar="NAME",
                    help="inner-loop control law, any registered name: "
                         + ", ".join(registered_laws())
                         + " (default: the scenario's, else uptac)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds (default: the scenario's, 40)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the plant's random draws")
    ap.add_argument("--out", type=Path, default=None,
                    help="run folder (default: runs/<scenario>-<law>-<time>/)")
    ap.add_argument("--gui", action="store_true", help="open the pybullet window")
    ap.add_argument("--no-record", action="store_true", help="run without the recorder")
    ap.add_argument("--no-plots", action="store_true", help="do not write the PNG figures")
    ap.add_argument("--domain", type=int, default=None,
                    help="ROS_DOMAIN_ID (default: one reserved host-wide in --domain-range)")
    ap.add_argument("--domain-range", default=None, metavar="LO-HI",
                    help=f"IDs to reserve from (default: ${domains.RANGE_ENV}, else 70-101)")
    ap.add_argument("--domain-wait", type=float, default=300.0, metavar="S",
                    help="wall seconds to wait for a free ID when all are in use (default 300)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--timings", action="store_true",
                    help="print when each part of the command ended (start-up, step 0, the "
                         "last step, metrics, figures; s since the command started) and store "
                         "them in summary.json (timings_s)")
    ap.add_argument("--composition", choices=COMPOSITIONS, default=DEFAULT_COMPOSITION,
                    help="one-process: plant, outer and inner loop as nodes of one process on "
                         "one executor (the recorder too), several times faster; per-node: "
                         "every node its own process (what you get starting the nodes by hand). "
                         "Same topics, QoS, parameters and, for the same seed, the same bag. "
                         f"Default: {DEFAULT_COMPOSITION} (the fastest, for runs and studies); "
                         "per-node to run a node elsewhere or to watch one node's process")
    ap.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                    help="stream the graph to the Foxglove app while it runs (Foxglove "
                         "WebSocket server on ws://localhost:PORT, default 8765)")
    ap.add_argument("--startup-timeout", type=float, default=60.0,
                    help="wall seconds allowed for the nodes to come up")
    split = ap.add_argument_group("across hosts (README, Across hosts)")
    split.add_argument("--nodes", default=None, metavar="N1,N2",
                       help="start only these nodes here (of " + ", ".join(NODE_ORDER) + "; "
                            "default: all); the plant's host waits for the others, started on "
                            "other hosts with --join. Needs --domain N (the same on every "
                            "host) or --discovery server=ADDR")
    split.add_argument("--join", action="store_true",
                       help="join the run of another host (the plant's): start --nodes "
                            "(default outer_loop,inner_loop) with the same scenario, overlays "
                            "and seed, nothing else; ends when that host's run ends or it has "
                            "been silent longer than the plant's command.timeout + "
                            f"{JOIN_LINK_MARGIN:g} s")
    split.add_argument("--discovery", default=None, metavar="SPEC",
                       help="how the hosts find each other: localhost (default; one host), "
                            "subnet (multicast on the local network), peers=ADDR[,ADDR] "
                            "(unicast to those hosts), server=ADDR[:PORT] (a Fast DDS "
                            "discovery server, started here when ADDR is this host's); "
                            f"default ${hosts.DISCOVERY_ENV}, else localhost")
    return ap.parse_args(argv)


#: A joined host gives up on the plant's host after the plant's command.timeout plus this
#: (wall s) of silence: by then the plant has missed a command and stopped.
JOIN_LINK_MARGIN = 2.0
#: The plant's host waits at most this (wall s) for joined hosts to stop their nodes (their
#: last answers reach the recorder) before it stops its own.
JOIN_STOP_WAIT = 15.0
#: Nodes that run only on the plant's host (the recorder writes the bag the summary is read
#: from), and what --join starts by default.
PLANT_HOST_NODES = ("plant", "recorder")
JOIN_DEFAULT_NODES = ("outer_loop", "inner_loop")


def local_nodes(args) -> tuple[list[str], str | None]:
    """(the graph's nodes this run_sim starts, an error or None): ``--nodes`` (default all;
    ``--join``: the controllers), without the recorder under ``--no-record``."""
    if args.nodes is None:
        chosen = list(JOIN_DEFAULT_NODES if args.join else NODE_ORDER)
    else:
        chosen = [n.strip() for n in args.nodes.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in NODE_ORDER]
    if unknown or not chosen:
        return [], f"--nodes {args.nodes!r}: unknown {unknown}; choose from {', '.join(NODE_ORDER)}"
    if args.join and any(n in PLANT_HOST_NODES for n in chosen):
        return [], ("--join starts controllers only: the plant and the recorder run on the host "
                    "that runs run_sim without --join")
    if not args.join and "plant" not in chosen:
        return [], ("--nodes without the plant: start the plant's host with --nodes "
                    "plant[,recorder,...] and the others with --join")
    if args.no_record:
        chosen = [n for n in chosen if n != "recorder"]
    return [n for n in NODE_ORDER if n in chosen], None


def build_scenario(args, repo: Path):
    """The run's checked, complete parameters from the command line (ScenarioError if bad)."""
    from ulpes_bringup.scenario import Layer, effective_scenario, layer_from_sets

    options = Layer("command line")
    if args.law is not None:
        options.sections.setdefault("inner_loop", {})["law"] = args.law
        options.labels[("inner_loop", "law")] = f"--law {args.law}"
    plant = {}
    if args.duration is not None:
        plant["duration"] = float(args.duration)
    if args.seed is not None:
        plant["seed"] = int(args.seed)
    if args.gui:
        plant["gui"] = True
    if plant:
        options.sections["plant"] = plant
    # scenario < --params files < the options < --set (the last word)
    return effective_scenario(args.scenario, overlays=args.params,
                              scenarios_dir=repo / "scenarios",
                              extra=[options, layer_from_sets(args.sets)])


def apply_run_settings(values: dict, args, out: Path, scenario_name: str,
                       nodes=None, wait_for=None) -> None:
    """run_sim's own settings, which no scenario overrides: sim time for all but the plant,
    the start-up handshake, and a recorder that writes into the run folder only.

    ``nodes``: the nodes that will run when only some do (a live graph of ``ulpes_testing``);
    ``wait_for``: the topics that other processes (the user's own controller) publish. The
    start-up handshake then waits only for publishers that will exist: the plant for the torque
    command and the assist reference when someone publishes them, the recorder's readiness only
    with a recorder; the recorder only for the topics of the nodes that run and ``wait_for``.
    ``None`` (run_sim): the whole graph."""
    everyone = values.setdefault("/**", {})
    everyone["use_sim_time"] = True
    for node in ("outer_loop", "inner_loop", "recorder"):
        values.setdefault(node, {})["use_sim_time"] = True
    from ulpes_common import topics

    plant = values.setdefault("plant", {})
    plant["use_sim_time"] = False  # the plant owns /clock
    # Start-up, from the graph's topic table: step 0 waits for the controllers and, when
    # recording, for the recorder's ready topic (deterministic start, no lost step); the
    # recorder is ready once it matched every topic the other running nodes (and ``wait_for``:
    # a user's own processes) publish in this run.
    running = list(nodes) if nodes is not None else (
        list(GRAPH_NODES) + ([] if args.no_record else ["recorder"]))
    record = "recorder" in running
    others = list(wait_for or ())
    plant["startup.wait_for_publishers"] = topics.startup_topics("plant", running, record, others)
    inner = values.setdefault("inner_loop", {})
    inner["startup.wait_for_publishers"] = topics.startup_topics("inner_loop", running, record,
                                                                 others)
    # The controllers follow the plant's mode (real-time: each answers only its newest state).
    for node in ("outer_loop", "inner_loop"):
        values.setdefault(node, {})["mode"] = plant.get("mode", "lockstep")
    rec = values.setdefault("recorder", {})
    rec["ready.wait_for_topics"] = topics.recorder_ready_topics(
        running, visualization=float(plant.get("visualization.rate", 50.0)) > 0) + [
        t for t in others if t != topics.RECORDER_READY]
    rec["bag.output_dir"] = str(out / "bag")
    rec["run.scenario_name"] = scenario_name
    rec["run.scenario_file"] = str(out / "params.yaml")
    rec["run.info"] = json.dumps({"scenario": scenario_name, "law": inner.get("law", "uptac"),
                                  "seed": plant.get("seed", 0), "duration": plant.get("duration"),
                                  "command": " ".join(sys.argv)})
    if getattr(args, "live", None) is not None and record:
        rec["live.port"] = args.live  # the live view served by the recorder (live_node)


def graph_environment(base: dict, domain: int, out: Path,
                      discovery: hosts.Discovery | None = None) -> dict:
    """The environment of the graph's processes: the run's ROS domain, discovery (default: on
    this host only; ``hosts.Discovery`` for a run across hosts), unbuffered uncoloured logs,
    and the folder where each node reports how it ended."""
    from ulpes_common.outcome import OUTCOME_DIR_ENV

    env = (discovery or hosts.Discovery()).environment(base)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    # Unbuffered: log lines reach us (and the progress bar) at once.
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    env["PYTHONUNBUFFERED"] = "1"
    env[OUTCOME_DIR_ENV] = str(out / "logs")  # each node reports how it ended (outcome.py)
    return env


#: summary.json's ``status`` (its first word) -> run_sim's exit status (ulpes_common.outcome:
#: 5 is run_sim's own, for a bag that lacks steps)
EXIT_STATUS = {"ok": 0, "failed": 1, "diverged": 3, "incomplete": 5, "interrupted": 130}


def run_status(failure: tuple[str, str] | None, diverged: str | None,
               interrupted: bool, gaps=()) -> str:
    """summary.json's ``status``: ``interrupted``, ``failed: <node>: <reason>``, ``diverged``,
    ``incomplete: <topic>: <what is missing>[; ...]`` (``gaps``: ``recording_gaps``) or ``ok``
    (the first that applies)."""
    if interrupted:
        return "interrupted"
    if failure:
        return f"failed: {failure[0]}: {failure[1]}"
    if diverged:
        return "diverged"
    return "incomplete: " + "; ".join(gaps) if gaps else "ok"


def judge_recording(summary: dict, out: Path, status: int, recorder_lost: str | None) -> int:
    """The run's status once the bag is read: a run that would be ``ok`` but whose bag lacks
    steps (``recording_gaps``; a recorder killed, ``recorder_lost``, gives the gaps against the
    run's planned steps) is ``incomplete: ...``, exit status 5; summary.json rewritten. A lost
    recorder whose bag cannot be read at all stays a failure, as it was."""
    gaps = summary.get("recording_gaps") or []
    if status != 0 or summary["status"] != "ok":
        return status
    if recorder_lost:
        summary["recorder_lost"] = recorder_lost
    if gaps:
        summary["status"] = run_status(None, None, False, gaps)
        status = EXIT_STATUS["incomplete"]
    elif recorder_lost:
        summary["status"] = run_status(("recorder", recorder_lost), None, False)
        status = EXIT_STATUS["failed"]
    else:
        return status
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    return status


def writable_folder(out: Path) -> str | None:
    """Why the run folder cannot be written (None: it can): checked before anything starts, so
    that a read-only or missing place fails at once, not as a recorder that cannot open its bag."""
    probe = out / "logs" / ".write-test"
    try:
        probe.parent.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"ulpes")
        probe.unlink()
    except OSError as exc:
        return f"{exc.strerror or exc} ({exc.filename or out})"
    return None


def cpu_per_step_us(start: dict[str, float], end: dict[str, float], steps: int) -> dict:
    """CPU time (user + system, all threads, the node's children included) per step of each
    process alive at both ends of the stepping, and their ``total``: what a step costs the
    machine, where wall time per step says what it costs the run (the two differ by what runs
    in parallel on the other core and by the time nothing runs). /proc counts in clock ticks
    (10 ms): over a 10 s run of 10 000 steps that is ±1 µs a step per process."""
    per_node = {name: round((end[name] - start[name]) / steps * 1e6, 1)
                for name in end if name in start}
    per_node["total"] = round(sum(per_node.values()), 1)
    return per_node


def finish_summary(summary: dict, out: Path, plots: bool, steps: int | None = None,
                   timings: Timings | None = None, bag=None) -> dict:
    """Add what the bag says (metrics, figures when ``plots``, its path) to ``summary`` and
    write it to ``out/summary.json``. ``steps``: the plant's own count of the steps it took;
    ``recording_gaps`` lists what the bag lacks of the plant's per-step topics (fewer messages
    than steps, a gap; empty: every step is in it). The run's status is the graph's, not the
    bag's. (``metrics.complete_recording`` says something else: the file is not truncated.)

    The bag is opened once and read in one pass: every topic of the metrics and, with
    ``plots``, of the figures (``Bag`` keeps the columns it has read, so the metrics, the stall
    counts and the figures take theirs from that pass). ``bag``: the run's columns held in
    memory (``ulpes_record.run_columns.RunColumns``: a direct run without a recording) instead
    of ``out/bag``."""
    timings = timings or Timings(False)
    folder = out / "bag"
    held = bag is not None
    if held or folder.exists():
        try:
            from ulpes_record.bag_reader import Bag
            from ulpes_record.metrics import SUMMARY_TOPICS, compute_metrics, recording_gaps

            bag = bag if held else Bag(folder)
            wanted = list(SUMMARY_TOPICS)
            if plots:
                from ulpes_record.plots import PLOT_TOPICS  # no matplotlib until drawing
                wanted += [t for t in PLOT_TOPICS if t not in wanted]
            bag.columns(wanted)
            summary["metrics"] = compute_metrics(bag)
            summary["recording_gaps"] = recording_gaps(summary["metrics"], steps)
            summary.update(stall_counts(bag))
        except Exception as exc:  # a broken bag must not hide the run's own status
            summary["metrics_error"] = f"{type(exc).__name__}: {exc}"
        try:  # what the nodes' raw readers dropped, per node and reason (/diagnostics)
            from ulpes_record.bag_reader import open_bag
            from ulpes_record.metrics import undecodable_payloads
            summary["undecodable_payloads"] = undecodable_payloads(open_bag(bag or folder))
        except Exception as exc:
            summary["undecodable_payloads_error"] = f"{type(exc).__name__}: {exc}"
        timings.mark("metrics")
        if plots:
            for thread in _PREFETCHING:
                thread.join()
            try:
                from ulpes_record.plots import write_plots
                summary["plots"] = [str(p) for p in write_plots(bag, out / "plots")]
            except Exception as exc:
                summary["plots_error"] = f"{type(exc).__name__}: {exc}"
            timings.mark("plots")
        if not held:
            summary["bag"] = str(folder)
    if timings.enabled:
        summary["timings_s"] = dict(timings.marks)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    return summary


def prefetch_summary_modules(plots: bool) -> None:
    """Import what reads the bag (and, with ``plots``, draws the figures: matplotlib) in a
    thread, while the graph shuts down after its last step (~1 s in which this process only
    waits), not after it. Only imports: the import lock makes the summary wait for a module
    still loading, and an import that fails fails again, reported, where it is used."""
    def load() -> None:
        try:
            import ulpes_record.metrics  # noqa: F401
            if plots:
                from ulpes_record.plots import load_matplotlib
                load_matplotlib()
        except Exception:
            pass

    import threading

    thread = threading.Thread(target=load, name="prefetch", daemon=True)
    _PREFETCHING.append(thread)
    thread.start()


#: The threads of :func:`prefetch_summary_modules`, joined before the figures are drawn
#: (``write_plots`` forks its drawing processes only when no other thread runs).
_PREFETCHING: list = []


def stall_counts(bag) -> dict:
    """Lock-step waits for a command longer than the plant's ``command.stall_after`` (a link
    or node that stalled but came back before ``command.timeout``): ``stalls`` and
    ``longest_command_wait_s`` from the plant's last /diagnostics (``bag``: a ``Bag`` or its
    path). Wall-clock facts, so they are the summary's, not ``metrics`` (a function of the
    messages only)."""
    from ulpes_record.bag_reader import open_bag
    from ulpes_record.metrics import plant_diagnostics

    diag = plant_diagnostics(open_bag(bag)) or {}
    if "stalls" not in diag:
        return {}
    return {"stalls": diag["stalls"], "longest_command_wait_s": diag.get("longest_wait")}


def process_outcome(name: str, node: NodeProcess, log_dir: Path) -> tuple[str, str, str]:
    """(node, status, reason) of a process that stopped: its exit code, and the message its node
    reported. The one-process graph's nodes report under their own names: the first report
    (the root cause) names the node."""
    from ulpes_common.outcome import EXIT_DIVERGED, describe_exit, read_outcome

    code = node.poll()
    reported = read_outcome(log_dir, name) or {}
    if name == GRAPH_PROCESS and not reported:
        found = sorted(log_dir.glob("*.outcome.json"), key=lambda f: f.stat().st_mtime)
        if found:
            reported = read_outcome(log_dir, found[0].name[:-len(".outcome.json")]) or {}
            name = reported.get("node", name)
    reason = reported.get("message") or f"exited: {describe_exit(code)}"
    if code == EXIT_DIVERGED:
        return name, "diverged", reason
    return name, "failed", reason


def main(argv=None, repo: Path | None = None) -> int:
    """run_sim's command line; ``repo`` holds ``scenarios/`` and the default ``runs/``."""
    from ulpes_bringup.scenario import ScenarioError
    from ulpes_bringup.validate import model_differences
    from ulpes_common.outcome import EXIT_DEADLINE, read_outcome

    repo = Path(repo or Path.cwd())
    args = parse_args(argv)
    timings = Timings(args.timings)
    here, refusal = local_nodes(args)
    try:
        discovery = hosts.parse_discovery(args.discovery)
    except hosts.DiscoveryError as exc:
        discovery, refusal = hosts.Discovery(), refusal or str(exc)
    whole = [n for n in NODE_ORDER if not (args.no_record and n == "recorder")]
    split = args.join or set(here) != set(whole)
    refusal = refusal or hosts.split_refusal(split, args.domain, discovery)
    if refusal:
        print(f"run_sim: {refusal}; nothing was started", file=sys.stderr)
        return 2
    try:
        scenario = build_scenario(args, repo)
    except ScenarioError as exc:
        n = len(exc.errors)
        print(f"run_sim: {n} error{'s' if n > 1 else ''} in the parameters; nothing was "
              "started:", file=sys.stderr)
        for line in exc.errors:
            print(f"  {line}", file=sys.stderr)
        return exc.exit_code
    timings.mark("checked")
    args.scenario_name = scenario.name
    scen_file = scenario.source or args.scenario
    law = scenario.get("inner_loop", "law", "uptac")
    args.law = law
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    suffix = "-join" if args.join else ""
    out = (args.out or repo / "runs" / f"{args.scenario_name}-{law}-{stamp}{suffix}").resolve()
    if (out / "bag").exists():
        print(f"run_sim: {out / 'bag'} already exists; choose another --out", file=sys.stderr)
        return 2
    unwritable = writable_folder(out)
    if unwritable:
        print(f"run_sim: the run folder {out} cannot be written: {unwritable}; nothing was "
              "started", file=sys.stderr)
        return 2
    before = {node: dict(params) for node, params in scenario.values.items()}
    # Split or not, every host computes the gates for the whole graph: the same params.yaml.
    apply_run_settings(scenario.values, args, out, args.scenario_name)
    overridden = [f"{node}.{name}" for (node, name), where in scenario.origin.items()
                  if node in before and name in before[node]
                  and scenario.values.get(node, {}).get(name) != before[node][name]]
    split_notice = None
    if split and ("plant", "command.on_timeout") not in scenario.origin:
        # Across a link, a missed command means a lost host: end there, named, not after
        # command.timeout per step for the rest of the run.
        scenario.values["plant"]["command.on_timeout"] = "stop"
        split_notice = ("plant.command.on_timeout = stop (a split run ends at the first "
                        "missed command; --set plant.command.on_timeout=continue to go on)")
    params_file = scenario.write(out / "params.yaml")
    duration = scenario.get("plant", "duration", 40.0)

    explicit_domain = hosts.split_domain(args.domain, discovery) if split else args.domain
    if explicit_domain is not None and args.domain is None:
        print(f"run_sim: ROS_DOMAIN_ID {explicit_domain} ($ROS_DOMAIN_ID, else 0: the same on "
              "every host of a run with a discovery server; --domain N to choose)", flush=True)
    try:  # held until this process exits: no other run on this host gets the same ID
        reservation = domains.domain_for_run(explicit_domain, args.domain_range, args.domain_wait,
                                             say=lambda m: print(m, file=sys.stderr, flush=True))
    except (domains.NoFreeDomain, ValueError) as exc:
        raise SystemExit(f"run_sim: {exc}") from None
    domain = reservation.domain
    env = graph_environment(os.environ, domain, out, discovery)

    extra = "".join(f" + {p}" for p in args.params) + "".join(f" --set {s}" for s in args.sets)
    print(f"run_sim: scenario {args.scenario_name} ({scen_file}{extra}), law {law}, "
          f"{duration:g} s sim, ROS_DOMAIN_ID {domain}\nrun_sim: run folder {out}", flush=True)
    if split or discovery.beyond_localhost:
        print(f"run_sim: {'joining a run split across hosts' if args.join else 'split run'}: "
              f"here {', '.join(here)}; discovery {discovery}", flush=True)
    if overridden:
        print("run_sim: notice: run_sim sets these itself (the given values are not used): "
              + ", ".join(sorted(overridden)), flush=True)
    if split_notice:
        print(f"run_sim: notice: {split_notice}", flush=True)
    differences = model_differences(scenario.values)
    if differences:
        print("run_sim: notice: the controllers' model differs from the plant: "
              + "; ".join(differences), flush=True)
    nodes: dict[str, NodeProcess] = {}
    progress = Progress(duration or None, enabled=not args.quiet and not args.join)
    interrupted = {"value": False}

    def on_signal(signum, frame):
        interrupted["value"] = True

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    status, failure = 0, None
    diverged = None
    recorder_lost = None  # how the recorder ended, when it stopped without a reason of its own
    t_wall0 = time.monotonic()
    plant_summary = {}
    memory = {"peak_graph_kib": 0, "peak_node_kib": {}}
    cpu: dict[str, dict[str, float]] = {}  # "start"/"end" of the stepping: node -> CPU s
    link = None
    this_host = hosts.host_info(here, "joined" if args.join else "plant host")
    link_timeout = float(scenario.get("plant", "command.timeout", 2.0)) + JOIN_LINK_MARGIN

    def first_dead():
        """A node that stopped when it should not have: (name, exit code); the plant may end by
        itself (duration reached)."""
        for name, p in nodes.items():
            code = p.poll()
            if code is None or (name in ("plant", GRAPH_PROCESS) and code == 0
                                and not args.join):
                continue
            return name, code
        return None

    try:
        if discovery.serves_here():
            nodes["discovery_server"] = NodeProcess("discovery_server",
                                                    discovery.server_command(), env, out / "logs")
        if split:
            _use_graph_environment(env)  # this process's own participant (HostLink)
            link = hosts.HostLink(this_host, domain)
        if args.live is not None and args.no_record:  # not waited for: nothing depends on it
            nodes["live"] = NodeProcess("live", node_command("live", params_file,
                                                             ["-p", f"live.port:={args.live}"]),
                                        env, out / "logs")
        if args.live is not None:
            print(f"run_sim: live view on ws://localhost:{args.live} (Foxglove: Open connection"
                  " → Foxglove WebSocket; layout docs/foxglove/ulpes.json)", flush=True)
        for name, argv_ in process_plan(args.composition, params_file, not args.no_record,
                                        RECORDER_IN_GRAPH, nodes=here):
            nodes[name] = NodeProcess(name, argv_, env, out / "logs")
            timings.mark("graph_started")
            if name == "recorder":
                if not _wait_for(lambda: (out / "bag" / "metadata.yaml").exists()
                                 or first_dead() is not None,
                                 args.startup_timeout, interrupted):
                    failure = ("recorder", "did not create its bag in time")
                    break
            if first_dead() is not None:
                break

        def cpu_now() -> dict[str, float]:
            by_group = group_cpu_s(n.proc.pid for n in nodes.values())
            return {name: by_group[n.proc.pid] for name, n in nodes.items()
                    if n.proc.pid in by_group}

        def watch_plant(line: str) -> None:
            # Display only (progress bar, real-time factor, CPU time of the stepping): outcomes
            # come from exit codes.
            if "start-up condition met" in line:
                timings.mark("step0")
                cpu["start"] = cpu_now()
                progress.start()
            if "sim_time=" in line:
                try:
                    progress.update(float(line.split("sim_time=")[1].split()[0]))
                except ValueError:
                    pass
            if "run finished" in line:
                timings.mark("last_step")
                cpu["end"] = cpu_now()
                plant_summary["line"] = line.strip()
                if not args.no_record and not args.join:
                    prefetch_summary_modules(plots=not args.no_plots)
        main_process = GRAPH_PROCESS if GRAPH_PROCESS in nodes else "plant"
        if main_process in nodes and not args.join:
            nodes[main_process].watchers.append(watch_plant)

        last_mem = 0.0
        joined = None
        while failure is None and not interrupted["value"]:
            if time.monotonic() - last_mem > 1.0:
                last_mem = time.monotonic()
                memory["peak_graph_kib"] = max(memory["peak_graph_kib"],
                                               sum(n.memory_kib() for n in nodes.values()))
                for name, n in nodes.items():
                    memory["peak_node_kib"][name] = max(memory["peak_node_kib"].get(name, 0),
                                                        n.memory_kib("VmHWM"))
            dead = first_dead()
            if dead is not None:
                name, code = dead
                name, kind, reason = process_outcome(name, nodes[name], out / "logs")
                if kind == "diverged":
                    diverged = reason
                elif name == "recorder" and read_outcome(out / "logs", name) is None:
                    recorder_lost = reason  # killed: the bag says what the run lacks
                else:
                    if link is not None and code == EXIT_DEADLINE:
                        name, reason = hosts.missing_node(reason, here, link.hosts())
                    failure = (name, reason)
                break
            if args.join:
                plant_host = link.host_of("plant")
                if plant_host is not None and joined is None:
                    joined = plant_host
                    print(f"run_sim: joined the run of {hosts.describe_host(plant_host)}",
                          flush=True)
                if plant_host is None and time.monotonic() - t_wall0 > args.startup_timeout:
                    failure = ("plant", f"no plant host heard within {args.startup_timeout:g} s "
                               f"(discovery {discovery}, ROS_DOMAIN_ID {domain})")
                elif plant_host is not None and plant_host.get("state") == "finished":
                    ended = plant_host.get("status", "ok")
                    if ended != "ok":
                        failure = ("plant", f"the plant's host ended the run: {ended}")
                    break
                elif plant_host is not None and plant_host["silent_s"] > link_timeout:
                    failure = ("plant", f"{hosts.describe_host(plant_host)} has been silent for "
                               f"{plant_host['silent_s']:.1f} s: the link to it is down or it "
                               "stopped")
            elif main_process in nodes and nodes[main_process].poll() == 0:
                break
            time.sleep(0.1)
    finally:
        progress.close()
        if interrupted["value"]:
            print("run_sim: interrupted; stopping the graph", file=sys.stderr, flush=True)
        if link is not None and not args.join:  # the joined hosts stop theirs first
            link.set_state("finished", status=run_status(failure, diverged,
                                                         interrupted["value"]))
            _wait_for(lambda: all(h.get("state") == "stopped" or h["silent_s"] > 1.0
                                  for h in link.hosts()), JOIN_STOP_WAIT, {"value": False})
        stop_all(nodes)
        if recorder_lost:  # its bag writer process closes the bag of what it was sent: let it
            _wait_for(lambda: not group_cpu_s([nodes["recorder"].proc.pid]), 10.0,
                      {"value": False})
        if link is not None:
            everyone = [dict(this_host, state="this host")] + link.hosts()
            if args.join:
                link.set_state("stopped")
            link.close(flush=1.0)
        else:
            everyone = [this_host]
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - t_wall0
    timings.mark("graph_stopped")
    placement = hosts.write_hosts_record(out / "hosts.json", everyone, discovery, domain)

    if failure:
        name, why = failure
        proc = nodes.get(name) or nodes.get(main_process)  # one-process: the node's host
        if proc is not None:
            print(f"run_sim: node '{name}' failed: {why}. Its last log lines "
                  f"({proc.log_path}):", file=sys.stderr)
            for line in proc.tail:
                print(f"    {line}", file=sys.stderr)
        else:
            print(f"run_sim: node '{name}' failed: {why}", file=sys.stderr)
        status = 1
    elif diverged:
        print(f"run_sim: {diverged}", file=sys.stderr)
        status = 3
    if interrupted["value"]:
        status = 130

    summary = {"scenario": args.scenario_name, "law": law, "run_folder": str(out),
               "composition": args.composition,
               "status": run_status(failure, diverged, status == 130),
               "wall_time": round(wall, 2)}
    if split or discovery.beyond_localhost:
        summary["hosts"] = placement
        summary["discovery"] = str(discovery)
    if diverged:
        summary["diverged"] = diverged
    if differences:
        summary["model_differences"] = differences
    rtf = _parse_rtf(plant_summary.get("line", ""))
    if rtf is not None:
        summary["real_time_factor"] = rtf
    # Sampled once per second while running: the sum of the nodes' resident memory.
    summary["peak_graph_memory_mib"] = round(memory["peak_graph_kib"] / 1024, 1)
    summary["peak_node_memory_mib"] = {k: round(v / 1024, 1)
                                       for k, v in memory["peak_node_kib"].items()}
    steps = _parse_steps(plant_summary.get("line", ""))
    if steps and "start" in cpu and "end" in cpu:
        summary["cpu_per_step_us"] = cpu_per_step_us(cpu["start"], cpu["end"], steps)
    planned = round(duration / float(scenario.get("plant", "physics.dt", 0.001)))
    finish_summary(summary, out, plots=not args.no_plots and status == 0,
                   steps=planned if recorder_lost else steps, timings=timings)
    status = judge_recording(summary, out, status, recorder_lost)
    _print_summary(summary)
    if summary.get("recording_gaps"):
        cause = (f"the recorder {recorder_lost}" if recorder_lost
                 else "a recorder that fell behind the graph or lost messages")
        print("run_sim: the recording is incomplete: " + "; ".join(summary["recording_gaps"])
              + f" ({cause}; status {summary['status']})", file=sys.stderr)
    timings.mark("done")
    if timings.enabled:
        print(timings.line(summary["wall_time"]), flush=True)
    return status


def _use_graph_environment(env: dict) -> None:
    """This process's ROS variables as the graph's (rcl and Fast DDS read them at init)."""
    for name in ("ROS_DOMAIN_ID", *hosts.DISCOVERY_VARIABLES):
        if name in env:
            os.environ[name] = env[name]
        else:
            os.environ.pop(name, None)


def _json_default(o):
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    return str(o)


def _parse_rtf(line: str):
    if "real-time factor" not in line:
        return None
    try:
        return float(line.split("real-time factor")[1].split(")")[0])
    except (IndexError, ValueError):
        return None


def _parse_steps(line: str) -> int | None:
    """The step count of the plant's 'run finished (…): N steps = …' line."""
    match = re.search(r"\): (\d+) steps = ", line)
    return int(match.group(1)) if match else None


def _wait_for(cond, timeout: float, interrupted) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not interrupted["value"]:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def _fmt_pair(v) -> str:
    if isinstance(v, (list, tuple)) and len(v) == 2:
        return f"[{_g(v[0])}, {_g(v[1])}]"
    return _g(v)


def _g(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _print_summary(summary: dict) -> None:
    m = summary.get("metrics", {})
    lines = [f"run_sim: {summary['status']} — scenario {summary['scenario']}, law {summary['law']}"]
    if m:
        for key, label in (("duration", "duration [s sim]"),
                           ("real_time_factor", "real-time factor"),
                           ("mean_abs_tracking_error", "mean |e| per joint [rad]"),
                           ("mean_abs_tracking_error_after_settling", "mean |e| after T_d [rad]"),
                           ("mean_abs_assist_torque_error", "mean |τ_da − τ_a| [N·m]"),
                           ("mean_abs_endpoint_error", "endpoint error x, y [m]"),
                           ("max_abs_motor_torque", "max |τ_m| [N·m]"),
                           ("funnel_violations_after_settling", "funnel violations after T_d"),
                           ("cycle_durations", "cycle durations [s]"),
                           ("deadline_misses", "deadline misses"),
                           ("stalls", "stalls (command waits)"),
                           ("longest_command_wait_s", "longest command wait [s]"),
                           ("rejected_commands", "rejected commands"),
                           ("late_steps", "real time: late steps"),
                           ("stale_command_steps", "real time: stale commands"),
                           ("command_age_max", "real time: command age max"),
                           ("command_age_mean", "real time: command age mean"),
                           ("no_command_steps", "real time: steps, no command")):
            val = summary.get(key, m.get(key, (m.get("realtime") or {}).get(key)))
            if val is None:
                continue
            if isinstance(val, list) and len(val) > 2:
                val = ", ".join(_g(v) for v in val)
            else:
                val = _fmt_pair(val)
            lines.append(f"  {label:30s} {val}")
    elif "metrics_error" in summary:
        lines.append(f"  metrics unavailable: {summary['metrics_error']}")
    else:  # no recording: only what run_sim measured itself
        if summary.get("real_time_factor") is not None:
            lines.append(f"  {'real-time factor':30s} {summary['real_time_factor']:.3g}")
    lines.append(f"  {'wall time [s]':30s} {summary['wall_time']:.1f}")
    for node, host in (summary.get("hosts") or {}).items():
        lines.append(f"  {'ran on: ' + node:30s} {host}")
    if summary.get("cpu_per_step_us"):
        per = summary["cpu_per_step_us"]
        parts = ", ".join(f"{k} {v:.0f}" for k, v in per.items() if k != "total")
        lines.append(f"  {'CPU per step [µs]':30s} {per['total']:.0f} ({parts})")
    if summary.get("peak_graph_memory_mib"):
        lines.append(f"  {'peak memory of the graph':30s} "
                     f"{summary['peak_graph_memory_mib']:.0f} MiB")
    bag = Path(summary["bag"]) if "bag" in summary else None
    if bag is not None and bag.is_dir():
        size = sum(f.stat().st_size for f in bag.iterdir()) / 2**20
        lines.append(f"  {'bag size':30s} {size:.1f} MiB")
    if "bag" in summary:
        lines.append(f"  {'recording':30s} {summary['bag']}")
    if summary.get("plots"):
        lines.append(f"  {'plots':30s} {Path(summary['plots'][0]).parent}")
    lines.append(f"  {'summary':30s} {Path(summary['run_folder']) / 'summary.json'}")
    print("\n".join(lines), flush=True)
