"""``bench.py graph``: the same Case-1 window in a direct loop (the floor), the one-process graph
and the per-node graph, each graph with and without recording; one table.

The direct loop calls the plant model, the outer-loop controller and the inner-loop controller in
the order and with the values the nodes exchange (the same scenario parameters and seed), with no
middleware: what the graph would cost if messages were free. The graphs are run by run_sim
(``--no-plots --quiet``); their wall time is the plant's, from step 0 to the last step (process
start-up excluded), their memory run_sim's peak of the graph's summed resident memory. The
direct loop's memory is its process's peak resident memory.

Timings depend on the machine and its load: this is a benchmark, never a test. ``--json FILE``
writes the rows and the budget with the date, commit, command and load average
(:func:`ulpes_bench.common.stamp`); ``docs/results/bench_graph/`` keeps them, and the README's
table is generated from the newest (:mod:`ulpes_bench.results_docs`).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MODES = ("direct", "one-process", "per-node")
COLUMNS = ("mode", "record", "wall_s", "rtf", "us_per_step", "ratio_to_direct", "cpu_us_per_step",
           "peak_rss_mib")


def scenario_parameters(scenario_file: Path, law: str = "uptac") -> dict:
    """{node: {param: value}}: the complete, checked parameters of a scenario file with ``law``
    (ulpes_bringup.scenario, what run_sim gives the nodes)."""
    from ulpes_bringup.scenario import effective_scenario

    return effective_scenario(Path(scenario_file), sets=[("inner_loop", "law", law)]).values


def direct_loop(scenario_file: Path, duration: float, law: str = "uptac") -> dict:
    """Run the window with no middleware; {'wall_s', 'cpu_s', 'steps', 'peak_rss_mib', 'final',
    'physics_us', 'physics_in_loop_us'}: the physics engine's calls per step alone
    (``physics_calls_us``) and inside a second, shorter run of this loop (``timed_physics``)."""
    from ulpes_control.inner_loop import InnerLoopController, inner_loop_params
    from ulpes_control.outer_loop import OUTER_LOOP_PARAMS, OuterLoopController
    from ulpes_sim.bench_physics import physics_calls_us, timed_physics
    from ulpes_sim.plant_model import PLANT_PARAMS, Plant

    p = scenario_parameters(scenario_file, law)

    def pick(section, specs):  # the model's parameters, without the node's plumbing
        names = {s.name for s in specs}
        return {k: v for k, v in p[section].items() if k in names}

    def model():
        return (Plant(pick("plant", PLANT_PARAMS), seed=int(p["plant"].get("seed", 0))),
                OuterLoopController(pick("outer_loop", OUTER_LOOP_PARAMS)),
                InnerLoopController(pick("inner_loop", inner_loop_params())))

    plant, outer, inner = model()
    steps = int(round(duration / plant.dt))
    t0, cpu0 = time.perf_counter(), time.process_time()
    _run_model(plant, outer, inner, steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    final = plant.measure()
    plant.close()
    in_loop_steps = min(steps, 5000)
    with timed_physics() as timed:
        plant, outer, inner = model()
        _run_model(plant, outer, inner, in_loop_steps)
        plant.close()
    return {"wall_s": wall, "cpu_s": cpu, "steps": steps,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "final": {"exo_position": list(final.exo_position),
                      "patient_position": list(final.patient_position)},
            "physics_us": physics_calls_us(pick("plant", PLANT_PARAMS), in_loop_steps),
            "physics_in_loop_us": timed.ns / in_loop_steps / 1e3}


def direct_child(duration: float, scenario_file: Path, env: dict | None = None) -> dict:
    """:func:`direct_loop` in a child process of its own (its memory is the loop's alone), with
    ``env`` (default: this process's); RuntimeError with the child's stderr if it fails."""
    res = subprocess.run([sys.executable, "-m", "ulpes_bench.graph", "--direct-only",
                          "--duration", f"{duration:g}", "--scenario-file", str(scenario_file)],
                         env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"the direct loop failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _run_model(plant, outer, inner, steps: int) -> None:
    """``steps`` steps of the plant and both controllers, exchanging what the nodes exchange."""
    dt_ns = int(round(plant.dt * 1e9))
    applied_motor = (0.0, 0.0)
    previous = None
    measure, step = plant.measure, plant.apply_and_step
    for k in range(steps):
        t = (k * dt_ns) * 1e-9  # the nodes' time: the stamp's integer ns, in s
        m = measure()
        if previous is not None:  # the outer loop gets step k-1's interaction before step k
            outer.record_interaction(previous.assist_torque, previous.muscle_torque)
        ref = outer.update(t, m.patient_position, m.patient_velocity)
        out = inner.update(t, m.exo_position, m.exo_velocity, applied_motor, m.patient_position,
                           m.patient_velocity, ref.assist_torque)
        previous = step(out.torque_saturated, tuple(ref.position), tuple(ref.velocity))
        applied_motor = previous.motor_torque


def graph_run(repo: Path, composition: str, record: bool, duration: float, out: Path,
              domain: int | None, scenario: str = "case1", law: str = "uptac") -> dict:
    """One run_sim run; {'wall_s', 'cpu_us_per_step', 'peak_rss_mib', 'status', 'writer_cpu_s'}
    from its summary."""
    cmd = [sys.executable, str(repo / "scripts" / "run_sim.py"), "--scenario", scenario,
           "--law", law, "--duration", f"{duration:g}", "--composition", composition,
           "--out", str(out), "--quiet", "--no-plots"]
    if not record:
        cmd.append("--no-record")
    if domain is not None:
        cmd += ["--domain", str(domain)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    summary_file = out / "summary.json"
    if res.returncode != 0 or not summary_file.is_file():
        raise RuntimeError(f"bench_graph: run_sim --composition {composition} "
                           f"{'' if record else '--no-record '}failed (status {res.returncode}):\n"
                           + (res.stdout + res.stderr)[-3000:])
    summary = json.loads(summary_file.read_text())
    rtf = summary.get("real_time_factor")
    if not rtf:
        raise RuntimeError(f"bench_graph: no real-time factor in {summary_file}")
    writer_cpu = None
    if record:
        from ulpes_record.bag_reader import Bag
        writer_cpu = Bag(out / "bag").recording_info.get("writer_cpu_s")
    return {"wall_s": duration / rtf, "peak_rss_mib": summary.get("peak_graph_memory_mib"),
            "cpu_us_per_step": summary.get("cpu_per_step_us", {}).get("total"),
            "status": summary.get("status"),
            "writer_cpu_s": float(writer_cpu) if writer_cpu else None}


def message_costs(count: int = 2000, repeat: int = 3) -> dict:
    """bench_cdr's per-message figures (wall time, µs) in a process of their own: {message: row}."""
    with tempfile.TemporaryDirectory(prefix="bench_budget_") as tmp:
        out = Path(tmp) / "cdr.json"
        res = subprocess.run([sys.executable, "-m", "ulpes_bench.cdr", "--count",
                              str(count), "--repeat", str(repeat), "--clock", "wall",
                              "--json", str(out)], capture_output=True, text=True)
        if res.returncode != 0 or not out.is_file():
            raise RuntimeError(f"bench_graph: bench_cdr failed:\n{res.stderr[-2000:]}")
        rows = json.loads(out.read_text())
    rows = rows["rows"] if isinstance(rows, dict) else rows
    return {r["message"]: r for r in rows}


#: Message type (bench_cdr's case name) of each per-step topic.
_CASE_OF = {"/clock": "Clock", "/ulpes/exo/joint_states": "JointState",
            "/ulpes/patient/joint_states": "JointState", "/ulpes/plant/interaction": "Interaction",
            "/ulpes/outer/assist_reference": "AssistReference",
            "/ulpes/exo/torque_command": "JointTorqueCommand",
            "/ulpes/inner/state": "InnerLoopState"}


#: Budget rows that are a part of the row above them (not added to the total).
SUB_ROW = "  of which "


def step_budget(direct_us: float, graph_us: float, recorded_us: float,
                writer_cpu_s: float | None, steps: int, costs: dict,
                physics_us: float | None = None,
                physics_in_loop_us: float | None = None) -> list[tuple[str, float]]:
    """One recorded one-process step split into (part, µs): the model (the direct loop), building
    and publishing the per-step messages (encode + publish to no reader, per message), their
    in-process delivery (per reader of the graph's nodes in the process, through the host's
    queue, ``topics.LocalDelivery``; the hosted recorder taps the bytes and the hosted nodes
    share one sim-time source, so /clock and the inner state have none), the executor and the
    rest (what the unrecorded graph costs beyond those),
    recording on the graph's thread (recorded − unrecorded) and recording elsewhere (the bag
    writer process's CPU time per step, on the other core)."""
    from ulpes_common import topics

    build = delivery = 0.0
    hosted = ("plant", "outer_loop", "inner_loop")
    for name, case in _CASE_OF.items():
        row = costs[case]
        readers = sum(name in topics.SUBSCRIBED.get(n, ()) for n in hosted)
        build += row["encode"] + row["bytes/none"]
        delivery += readers * max(0.0, row["bytes/1 local"] - row["bytes/none"])
    rest = graph_us - direct_us - build - delivery
    # The engine's calls timed inside the running model, and the same calls in a loop of their
    # own (hot caches): the first is the model's real floor, the gap is what the rest of the
    # step costs them in caches.
    physics = [(SUB_ROW + name, us) for name, us in
               (("the physics engine's calls, in the loop", physics_in_loop_us),
                ("the same calls alone (hot caches)", physics_us)) if us]
    return [("model (plant + controllers, the direct loop)", direct_us), *physics,
            ("building and publishing the per-step messages", build),
            ("in-process delivery (per reader)", delivery),
            ("executor and the rest", rest),
            ("recording, on the graph's thread", recorded_us - graph_us),
            ("recording elsewhere (bag writer process, CPU)",
             writer_cpu_s / steps * 1e6 if writer_cpu_s else float("nan"))]


def format_budget(parts: list[tuple[str, float]]) -> str:
    on_thread = sum(v for k, v in parts if not k.startswith(SUB_ROW) and "elsewhere" not in k)
    width = max(48, *(len(name) for name, _ in parts))
    lines = [f"{'one recorded one-process step':{width}s} {'µs':>8s} {'share':>6s}",
             "-" * (width + 16)]
    for name, us in parts:
        share = f"{100 * us / on_thread:5.1f}%" if "elsewhere" not in name else "   -  "
        lines.append(f"{name:{width}s} {us:8.1f} {share}")
    lines.append(f"{'total on the graph thread':{width}s} {on_thread:8.1f}")
    return "\n".join(lines)


def row(mode: str, record: bool, wall_s: float, duration: float, steps: int,
        floor_us: float | None, peak_rss_mib, cpu_us_per_step: float | None = None) -> dict:
    """One table row. ``cpu_us_per_step``: CPU time of every process of the mode per step (all
    threads, both cores): above ``us_per_step`` when work runs in parallel on the other core."""
    us = wall_s / steps * 1e6
    return {"mode": mode, "record": record, "wall_s": round(wall_s, 4),
            "rtf": round(duration / wall_s, 3), "us_per_step": round(us, 1),
            "ratio_to_direct": round(us / floor_us, 2) if floor_us else None,
            "cpu_us_per_step": None if cpu_us_per_step is None else round(cpu_us_per_step, 1),
            "peak_rss_mib": None if peak_rss_mib is None else round(float(peak_rss_mib), 1)}


def format_table(rows: list[dict]) -> str:
    head = f"{'mode':12s} {'record':6s} {'wall [s]':>9s} {'RTF':>7s} {'µs/step':>9s} " \
           f"{'× direct':>9s} {'CPU µs/step':>12s} {'peak RSS [MiB]':>15s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        ratio = "-" if r["ratio_to_direct"] is None else f"{r['ratio_to_direct']:.2f}"
        rss = "-" if r["peak_rss_mib"] is None else f"{r['peak_rss_mib']:.0f}"
        cpu = "-" if r.get("cpu_us_per_step") is None else f"{r['cpu_us_per_step']:.1f}"
        lines.append(f"{r['mode']:12s} {'yes' if r['record'] else 'no':6s} {r['wall_s']:9.2f} "
                     f"{r['rtf']:7.2f} {r['us_per_step']:9.1f} {ratio:>9s} {cpu:>12s} {rss:>15s}")
    return "\n".join(lines)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="bench.py graph", description="Case 1 (UPTAC) in a direct loop with no middleware "
        "(the floor), the one-process graph and the per-node graph, with and without "
        "recording; prints wall time, real-time factor, µs per step, ratio to the floor and "
        "peak memory.")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--json", type=Path, default=None, help="also write the table to this file")
    ap.add_argument("--modes", default=",".join(MODES),
                    help="comma-separated subset of " + ", ".join(MODES) + " (default: all)")
    ap.add_argument("--domain", type=int, default=None,
                    help="ROS_DOMAIN_ID of the graph runs (default: run_sim's)")
    ap.add_argument("--out", type=Path, default=None,
                    help="folder for the graph runs (default: a temporary one, removed)")
    ap.add_argument("--no-budget", action="store_true",
                    help="skip the per-step budget of the recorded one-process step (it needs "
                         "the direct row and both one-process rows; ~20 s of message costs)")
    ap.add_argument("--direct-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--scenario-file", type=Path, default=None, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv=None, repo: Path | None = None) -> int:
    from .common import REPO, finish, load_line, provenance_line, stamp

    repo = Path(repo or REPO)
    args = parse_args(argv)
    scenario_file = args.scenario_file or repo / "scenarios" / "case1.yaml"
    if args.direct_only:  # the child process of the direct row: its own memory, nothing else
        print(json.dumps(direct_loop(scenario_file, args.duration)))
        return 0
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise SystemExit(f"bench_graph: unknown mode(s) {bad}; known: {', '.join(MODES)}")
    head = stamp("graph", argv, repo)
    head["duration_s"] = args.duration
    print(f"bench_graph: Case 1, UPTAC, {args.duration:g} s sim; {provenance_line(head)}",
          flush=True)
    rows: list[dict] = []
    floor_us, physics_us = None, (None, None)
    steps = int(round(args.duration / 0.001))
    if "direct" in modes:
        try:
            d = direct_child(args.duration, scenario_file)
        except RuntimeError as exc:
            raise SystemExit(f"bench_graph: {exc}") from None
        steps = d["steps"]
        floor_us = d["wall_s"] / steps * 1e6
        physics_us = d.get("physics_us"), d.get("physics_in_loop_us")
        rows.append(row("direct", False, d["wall_s"], args.duration, steps, floor_us,
                        d["peak_rss_mib"], d["cpu_s"] / steps * 1e6))
        print(format_table(rows).splitlines()[-1], flush=True)
    runs = {}
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        base = args.out or Path(tmp)
        for mode in ("one-process", "per-node"):
            if mode not in modes:
                continue
            for record in (False, True):
                out = base / f"{mode}-{'record' if record else 'norecord'}-{time.time_ns()}"
                g = runs[(mode, record)] = graph_run(repo, mode, record, args.duration, out,
                                                     args.domain)
                rows.append(row(mode, record, g["wall_s"], args.duration, steps, floor_us,
                                g["peak_rss_mib"], g["cpu_us_per_step"]))
                print(format_table(rows).splitlines()[-1], flush=True)
    budget = None
    if floor_us and ("one-process", True) in runs and not args.no_budget:
        us = {k: v["wall_s"] / steps * 1e6 for k, v in runs.items()}
        budget = step_budget(floor_us, us[("one-process", False)], us[("one-process", True)],
                             runs[("one-process", True)]["writer_cpu_s"], steps, message_costs(),
                             *physics_us)
    print()
    print(format_table(rows))
    if budget:
        print()
        print(format_budget(budget))
    print(f"({load_line()} at the end)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {**finish(head), "rows": rows, "budget_us": dict(budget or [])}
        args.json.write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
