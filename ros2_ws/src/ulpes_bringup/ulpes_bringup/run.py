"""run_sim: start the graph for one scenario, record it, print and save a summary.

The front end ``scripts/run_sim.py`` sets up the environment and calls :func:`main`.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import signal
import sys
import time
from pathlib import Path

from ulpes_bringup import domains
from ulpes_bringup.nodes import NODE_ORDER, node_command
from ulpes_bringup.processes import NodeProcess, stop_all
from ulpes_bringup.scenario import effective_parameters, scenario_path

LAWS = ("uptac", "tde_smc", "blf_smc", "ipd")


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


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description="Run the ULPES-Sim graph for one scenario, record it to MCAP, print and save a summary.",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="case1",
                    help="case1|case2i|case2ii|case3 or a ROS 2 parameter YAML with a section per "
                         "node (default: case1)")
    ap.add_argument("--law", choices=LAWS, default=None,
                    help="inner-loop control law (default: the scenario's, else uptac)")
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
    ap.add_argument("--startup-timeout", type=float, default=60.0,
                    help="wall seconds allowed for the nodes to come up")
    return ap.parse_args(argv)


def main(argv=None, repo: Path | None = None) -> int:
    """run_sim's command line; ``repo`` holds ``scenarios/`` and the default ``runs/``."""
    repo = Path(repo or Path.cwd())
    args = parse_args(argv)
    import yaml

    scen_file = scenario_path(args.scenario, repo / "scenarios")
    args.scenario_name = scen_file.stem
    scen_doc = yaml.safe_load(scen_file.read_text()) or {}
    law = args.law or (scen_doc.get("inner_loop", {}) or {}).get("ros__parameters", {}).get(
        "law", "uptac")
    args.law = law
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = (args.out or repo / "runs" / f"{args.scenario_name}-{law}-{stamp}").resolve()
    if (out / "bag").exists():
        raise SystemExit(f"run_sim: {out / 'bag'} already exists; choose another --out")
    (out / "logs").mkdir(parents=True, exist_ok=True)
    params = effective_parameters(scen_file, args, out)
    params_file = out / "params.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    duration = params["plant"]["ros__parameters"].get("duration", 40.0)

    env = dict(os.environ)
    try:  # held until this process exits: no other run on this host gets the same ID
        reservation = domains.domain_for_run(args.domain, args.domain_range, args.domain_wait,
                                             say=lambda m: print(m, file=sys.stderr, flush=True))
    except (domains.NoFreeDomain, ValueError) as exc:
        raise SystemExit(f"run_sim: {exc}") from None
    domain = reservation.domain
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"  # log lines reach us (and the progress bar) at once
    env["PYTHONUNBUFFERED"] = "1"

    print(f"run_sim: scenario {args.scenario_name} ({scen_file}), law {law}, {duration:g} s sim, "
          f"ROS_DOMAIN_ID {domain}\nrun_sim: run folder {out}", flush=True)
    nodes: dict[str, NodeProcess] = {}
    progress = Progress(duration or None, enabled=not args.quiet)
    interrupted = {"value": False}

    def on_signal(signum, frame):
        interrupted["value"] = True

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    status, failure = 0, None
    t_wall0 = time.monotonic()
    plant_summary = {}
    memory = {"peak_graph_kib": 0, "peak_node_kib": {}}
    try:
        order = [n for n in NODE_ORDER if not (args.no_record and n == "recorder")]
        for name in order:
            nodes[name] = NodeProcess(name, node_command(name, params_file), env, out / "logs")
            if name == "recorder":
                if not _wait_for(lambda: (out / "bag" / "metadata.yaml").exists()
                                 or nodes["recorder"].poll() is not None,
                                 args.startup_timeout, interrupted):
                    failure = ("recorder", "did not create its bag in time")
                    break
                if nodes["recorder"].poll() is not None:
                    failure = ("recorder", f"exited with status {nodes['recorder'].poll()}")
                    break

        def watch_plant(line: str) -> None:
            if "start-up condition met" in line:
                progress.start()
            if "sim_time=" in line:
                try:
                    progress.update(float(line.split("sim_time=")[1].split()[0]))
                except ValueError:
                    pass
            if "run finished" in line:
                plant_summary["line"] = line.strip()
        if "plant" in nodes:
            nodes["plant"].watchers.append(watch_plant)

        last_mem = 0.0
        while failure is None and not interrupted["value"]:
            if time.monotonic() - last_mem > 1.0:
                last_mem = time.monotonic()
                memory["peak_graph_kib"] = max(memory["peak_graph_kib"],
                                               sum(n.memory_kib() for n in nodes.values()))
                for name, n in nodes.items():
                    memory["peak_node_kib"][name] = max(memory["peak_node_kib"].get(name, 0),
                                                        n.memory_kib("VmHWM"))
            plant_code = nodes["plant"].poll() if "plant" in nodes else 0
            dead = [n for n, p in nodes.items() if n != "plant" and p.poll() is not None]
            if dead:
                failure = (dead[0], f"exited with status {nodes[dead[0]].poll()} during the run")
                break
            if plant_code is not None:
                if plant_code != 0:
                    failure = ("plant", f"exited with status {plant_code}")
                break
            time.sleep(0.1)
    finally:
        progress.close()
        if interrupted["value"]:
            print("run_sim: interrupted; stopping the graph", file=sys.stderr, flush=True)
        stop_all(nodes)
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - t_wall0

    if failure:
        name, why = failure
        print(f"run_sim: node '{name}' {why}. Its last log lines ({nodes[name].log_path}):",
              file=sys.stderr)
        for line in nodes[name].tail:
            print(f"    {line}", file=sys.stderr)
        status = 1
    if interrupted["value"]:
        status = 130

    bag = out / "bag"
    summary = {"scenario": args.scenario_name, "law": law, "run_folder": str(out),
               "status": "ok" if status == 0 else ("interrupted" if status == 130 else "failed"),
               "wall_time": round(wall, 2)}
    rtf = _parse_rtf(plant_summary.get("line", ""))
    if rtf is not None:
        summary["real_time_factor"] = rtf
    # Sampled once per second while running: the sum of the nodes' resident memory.
    summary["peak_graph_memory_mib"] = round(memory["peak_graph_kib"] / 1024, 1)
    summary["peak_node_memory_mib"] = {k: round(v / 1024, 1)
                                       for k, v in memory["peak_node_kib"].items()}
    if bag.exists():
        try:
            from ulpes_record.metrics import compute_metrics
            summary["metrics"] = compute_metrics(bag)
        except Exception as exc:  # a broken bag must not hide the run's own status
            summary["metrics_error"] = f"{type(exc).__name__}: {exc}"
        if not args.no_plots and status == 0:
            try:
                from ulpes_record.plots import write_plots
                summary["plots"] = [str(p) for p in write_plots(bag, out / "plots")]
            except Exception as exc:
                summary["plots_error"] = f"{type(exc).__name__}: {exc}"
        summary["bag"] = str(bag)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    _print_summary(summary)
    return status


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
                           ("rejected_commands", "rejected commands")):
            val = summary.get(key, m.get(key))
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
    if summary.get("peak_graph_memory_mib"):
        lines.append(f"  {'peak memory of the graph':30s} {summary['peak_graph_memory_mib']:.0f} MiB")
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
