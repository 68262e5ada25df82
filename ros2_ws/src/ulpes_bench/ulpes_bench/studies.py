"""``bench.py studies``: the wall time of the studies, one run at a time (``--serial``) against the
Ray default, in one call.

    python3 scripts/bench.py studies [--out results/bench_studies] [--modes serial,ray]
                                     [--sweep-args "..."] [--mc-args "..."] [--ray-address ADDR]

Runs, for each mode, the default sensitivity sweep (``scripts/sweep.py``: 45 runs of 2 s) and a
32-seed Case-3 Monte-Carlo for UPTAC, TDE-SMC and BLF-SMC (``scripts/montecarlo.py --seeds 32``,
96 runs of 40 s), each study as its own process (so each pays its Ray start-up, as a user's call
does), each into its own folder. ``--sweep-args``/``--mc-args`` replace the studies' arguments
(e.g. tiny settings to try the command: ``--mc-args "--seeds 2 --laws uptac --duration 1"``).
Writes ``bench.md`` and ``bench.json``: per study and mode the wall time, the runs, the load
average before and after, and whether the serial and Ray results are equal (they must be: every
run is deterministic); the JSON also has the date, commit and load average of the invocation.

The default measurement is long (61 min on 2 cores at 63e818f, 34 of them the serial
Monte-Carlo): run it on a quiet machine.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

STUDIES = {  # name: (script, default arguments)
    "sweep": ("sweep.py", []),
    "montecarlo": ("montecarlo.py", ["--scenario", "case3", "--laws", "uptac,tde_smc,blf_smc",
                                     "--seeds", "32"]),
}


def _comparable(study: str, res: dict):
    """What must be equal between modes: per-run statuses and metrics."""
    if study == "sweep":
        keys = ("name", "status", "violations_after_Td", "mean_abs_e_after_Td",
                "max_abs_e_after_Td", "max_abs_tau_m", "limited_steps")
        return [{k: p.get(k) for k in keys} for p in res["points"]]
    # every run's metrics, bit for bit: the engines and modes must give the same runs
    return {"statistics": res["statistics"],
            "runs": [(r["law"], r["seed"], r["status"], (r.get("summary") or {}).get("metrics"))
                     for r in res["runs"]]}


def parse_mode(mode: str) -> tuple[str, str | None]:
    """``serial`` or ``ray``, optionally ``:direct`` or ``:graph`` (the study's ``--engine``;
    none: the study's default) -> (how, engine)."""
    how, _, engine = mode.partition(":")
    if how not in ("serial", "ray") or engine not in ("", "direct", "graph"):
        raise SystemExit(f"bench.py studies: mode {mode!r}: serial or ray, optionally "
                         ":direct or :graph")
    return how, engine or None


def slot_seconds(row: dict) -> float | None:
    """Wall seconds a run held a slot: the wall time times the slots in use, per run."""
    if not row.get("runs"):
        return None
    # (rows written before the slots were recorded: a local instance, one slot per core)
    slots = (1 if parse_mode(row["mode"])[0] == "serial"
             else row.get("slots") or os.cpu_count() or 1)
    return row["wall_time"] * slots / row["runs"]


def table(rows: list[dict], equal: dict, direct_loop_s: float | None = None) -> list[str]:
    """The table of ``bench.md`` (also the README's, made from the newest JSON in
    ``docs/results/bench_studies/``) and, per study, the speed-up and whether the results of
    every mode are equal. ``direct_loop_s``: the direct loop's time for one run of the
    Monte-Carlo's length, measured in the same invocation (a run's slot-seconds against it)."""
    md = ["| study | mode | runs | wall [s] | slot-s per run | × direct loop | "
          "load avg before → after (1 min) | exit |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        per = slot_seconds(r)
        ratio = (f"{per / direct_loop_s:.2f}" if per and direct_loop_s
                 and r["study"] == "montecarlo" else "-")
        md.append(f"| {r['study']} | {r['mode']} | {r['runs']} | {r['wall_time']:.0f} | "
                  f"{per:.1f} | {ratio} | {r['load_before'][0]} → {r['load_after'][0]} | "
                  f"{r['exit']} |" if per is not None else
                  f"| {r['study']} | {r['mode']} | {r['runs']} | {r['wall_time']:.0f} | - | - | "
                  f"{r['load_before'][0]} → {r['load_after'][0]} | {r['exit']} |")
    if direct_loop_s:
        md.append(f"\nThe direct loop (the models alone, `bench.py graph`'s floor) ran one "
                  f"Monte-Carlo run's length in {direct_loop_s:.2f} s in the same invocation.")
    for study in dict.fromkeys(r["study"] for r in rows):
        w = {r["mode"]: r["wall_time"] for r in rows if r["study"] == study}
        if "serial" in w and "ray" in w and w["ray"]:
            md.append(f"\n{study}: Ray / serial = {w['ray'] / w['serial']:.2f} "
                      f"(speed-up {w['serial'] / w['ray']:.2f}×)")
        if study in equal:
            md.append(f"{study}: results of every mode equal: {equal[study]}")
    return md


def _slots(folder: Path, how: str) -> int:
    """The graph slots the study ran on (its results.json says), 1 for a serial one."""
    if how == "serial":
        return 1
    try:
        res = json.loads((folder / "results.json").read_text())
    except (OSError, ValueError):
        return os.cpu_count() or 1
    return int(res.get("slots") or res.get("config", {}).get("slots") or os.cpu_count() or 1)


def main(argv=None, repo: Path | None = None) -> int:
    from .common import REPO, finish, provenance_line, stamp

    repo = Path(repo or REPO)
    ap = argparse.ArgumentParser(prog="bench.py studies",
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument("--out", type=Path, default=repo / "results" / "bench_studies")
    ap.add_argument("--modes", default="serial,ray",
                    help="comma-separated: serial or ray, each optionally :direct or :graph "
                         "(the studies' --engine; default: each study's own)")
    ap.add_argument("--studies", default="sweep,montecarlo")
    ap.add_argument("--sweep-args", default=None, help="arguments of sweep.py (default: none)")
    ap.add_argument("--mc-args", default=None,
                    help="arguments of montecarlo.py (default: case3, 3 laws, 32 seeds)")
    ap.add_argument("--ray-address", default=None, help="run the 'ray' mode on this cluster")
    args = ap.parse_args(argv)
    head = stamp("studies", argv, repo)
    print(f"bench_studies: {provenance_line(head)}", flush=True)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    studies = [s.strip() for s in args.studies.split(",") if s.strip()]
    extra = {"sweep": args.sweep_args, "montecarlo": args.mc_args}
    rows, results = [], {}
    for study in studies:
        script, default = STUDIES[study]
        study_args = shlex.split(extra[study]) if extra[study] is not None else default
        for mode in modes:
            folder = out / f"{study}-{mode}"
            cmd = [sys.executable, str(repo / "scripts" / script), *study_args,
                   "--out", str(folder)]
            how, engine = parse_mode(mode)
            if engine:
                cmd += ["--engine", engine]
            if how == "serial":
                cmd.append("--serial")
            elif args.ray_address:
                cmd += ["--ray-address", args.ray_address]
            load0 = os.getloadavg()
            print(f"bench_studies: {study} {mode}: {' '.join(cmd[1:])}", flush=True)
            t0 = time.monotonic()
            code = subprocess.call(cmd)
            wall = time.monotonic() - t0
            load1 = os.getloadavg()
            res = {}
            try:
                res = json.loads((folder / "results.json").read_text())
            except (OSError, ValueError):
                pass
            n = len(res.get("points") or res.get("runs") or [])
            results[(study, mode)] = res
            rows.append({"study": study, "mode": mode, "exit": code, "wall_time": round(wall, 1),
                         "runs": n, "slots": _slots(folder, how),
                         "load_before": [round(x, 2) for x in load0],
                         "load_after": [round(x, 2) for x in load1], "command": cmd[1:]})
            print(f"bench_studies: {study} {mode}: {wall:.0f} s wall, {n} runs, exit {code}",
                  flush=True)
    equal = {}
    for study in studies:
        if all((study, m) in results and results[(study, m)] for m in modes) and len(modes) > 1:
            first = _comparable(study, results[(study, modes[0])])
            equal[study] = all(_comparable(study, results[(study, m)]) == first
                               for m in modes[1:])
    direct_loop_s = None
    if "montecarlo" in studies:
        from .graph import direct_child

        mc = shlex.split(extra["montecarlo"]) if extra["montecarlo"] is not None else []
        duration = float(mc[mc.index("--duration") + 1]) if "--duration" in mc else 40.0
        direct_loop_s = round(direct_child(duration, repo / "scenarios" / "case3.yaml")["wall_s"],
                              3)
        print(f"bench_studies: the direct loop, {duration:g} s of Case 3: {direct_loop_s} s",
              flush=True)
    md = ["# Studies: wall time, serial against Ray, per engine", "",
          f"`python3 scripts/bench.py studies "
          f"{shlex.join(argv if argv is not None else sys.argv[1:])}` on {os.cpu_count()} cores "
          f"({provenance_line(head)}).", "", *table(rows, equal, direct_loop_s)]
    (out / "bench.md").write_text("\n".join(md) + "\n")
    (out / "bench.json").write_text(json.dumps({**finish(head), "rows": rows, "equal": equal,
                                                "direct_loop_s": direct_loop_s}, indent=2))
    print("\n".join(md))
    return 0 if all(r["exit"] == 0 for r in rows) and all(equal.values()) else 1
