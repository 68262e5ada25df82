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
    return {"statistics": res["statistics"],
            "runs": [(r["law"], r["seed"], r["status"]) for r in res["runs"]]}


def table(rows: list[dict], equal: dict) -> list[str]:
    """The table of ``bench.md`` (also the README's, made from the newest JSON in
    ``docs/results/bench_studies/``) and, per study, the speed-up and whether the results of
    every mode are equal."""
    md = ["| study | mode | runs | wall [s] | per run [s] | load avg before → after (1 min) | "
          "exit |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['study']} | {r['mode']} | {r['runs']} | {r['wall_time']:.0f} | "
                  f"{r['wall_time'] / max(1, r['runs']):.1f} | {r['load_before'][0]} → "
                  f"{r['load_after'][0]} | {r['exit']} |")
    for study in dict.fromkeys(r["study"] for r in rows):
        w = {r["mode"]: r["wall_time"] for r in rows if r["study"] == study}
        if "serial" in w and "ray" in w and w["ray"]:
            md.append(f"\n{study}: Ray / serial = {w['ray'] / w['serial']:.2f} "
                      f"(speed-up {w['serial'] / w['ray']:.2f}×)")
        if study in equal:
            md.append(f"{study}: results of every mode equal: {equal[study]}")
    return md


def main(argv=None, repo: Path | None = None) -> int:
    from .common import REPO, finish, provenance_line, stamp

    repo = Path(repo or REPO)
    ap = argparse.ArgumentParser(prog="bench.py studies",
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument("--out", type=Path, default=repo / "results" / "bench_studies")
    ap.add_argument("--modes", default="serial,ray")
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
            if mode == "serial":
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
                         "runs": n, "load_before": [round(x, 2) for x in load0],
                         "load_after": [round(x, 2) for x in load1], "command": cmd[1:]})
            print(f"bench_studies: {study} {mode}: {wall:.0f} s wall, {n} runs, exit {code}",
                  flush=True)
    equal = {}
    for study in studies:
        if all((study, m) in results and results[(study, m)] for m in modes) and len(modes) > 1:
            first = _comparable(study, results[(study, modes[0])])
            equal[study] = all(_comparable(study, results[(study, m)]) == first
                               for m in modes[1:])
    md = ["# Studies: wall time, serial against Ray", "",
          f"`python3 scripts/bench.py studies "
          f"{shlex.join(argv if argv is not None else sys.argv[1:])}` on {os.cpu_count()} cores "
          f"({provenance_line(head)}).", "", *table(rows, equal)]
    (out / "bench.md").write_text("\n".join(md) + "\n")
    (out / "bench.json").write_text(json.dumps({**finish(head), "rows": rows, "equal": equal},
                                               indent=2))
    print("\n".join(md))
    return 0 if all(r["exit"] == 0 for r in rows) and all(equal.values()) else 1
