#!/usr/bin/env python3
"""Measure the graph across two hosts on this machine (docs/performance.md, Across hosts; root).

    python3 tests/bench_across_hosts.py [--duration 10] [--repeat 1] [--domain 99]

Lock-step Case 1 (seed 0) on one host (one-process and per-node), then split over two network
namespaces joined by a veth pair (``ulpes_testing.netns``: the plant and recorder in one, the
controllers in the other, Fast DDS over UDP only) for each discovery method; then real-time mode
on one host and across the link. Prints one JSON line per run (status, the plant's real-time
factor, wall time, stalls, real-time counters, the load average before and after) and waits
while /tmp/ULPES_QUIET exists (someone benchmarks). Not a test: numbers, for the README.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))
import _bootstrap  # noqa: E402

QUIET = Path("/tmp/ULPES_QUIET")


def _load() -> str:
    return Path("/proc/loadavg").read_text().split()[0]


def _summary(folder: Path) -> dict:
    s = json.loads((folder / "summary.json").read_text())
    m = s.get("metrics") or {}
    return {"status": s["status"], "rtf": s.get("real_time_factor"), "wall": s["wall_time"],
            "steps": m.get("steps"), "stalls": s.get("stalls"),
            "longest_wait": s.get("longest_command_wait_s"), "realtime": m.get("realtime")}


def main() -> int:
    from ulpes_testing.netns import UDP_ONLY, Hosts

    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--domain", type=int, default=99)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ulpes-bench-across-hosts"))
    args = ap.parse_args()
    run_sim = [sys.executable, str(REPO / "scripts" / "run_sim.py"), "--quiet", "--no-plots",
               "--duration", f"{args.duration:g}", "--seed", "0"]

    def one_host(folder: Path, extra: list[str]) -> None:
        subprocess.run(run_sim + ["--out", str(folder)] + extra, capture_output=True,
                       timeout=1800)

    def split(folder: Path, method: str, extra: list[str]) -> None:
        with Hosts.create() as net:
            a, b = net["a"].address, net["b"].address
            disc = {"subnet": ("subnet", "subnet"), "peers": (f"peers={b}", f"peers={a}"),
                    "server": (f"server={a}", f"server={a}")}[method]
            env = dict(os.environ, **UDP_ONLY)
            common = ["--domain", str(args.domain)] + extra
            main = subprocess.Popen(net["a"].command(run_sim + [
                "--out", str(folder), "--nodes", "plant,recorder", "--discovery", disc[0],
                *common]), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            join = subprocess.Popen(net["b"].command(run_sim + [
                "--out", f"{folder}-join", "--join", "--discovery", disc[1], *common]), env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            main.wait(1800)
            join.wait(120)

    realtime = ["--set", "plant.mode=realtime"]
    plan = [("one-host", lambda f: one_host(f, [])),
            ("one-host per-node", lambda f: one_host(f, ["--composition", "per-node"])),
            *[(f"split {m}", lambda f, m=m: split(f, m, [])) for m in ("subnet", "peers",
                                                                      "server")],
            ("real-time one-host", lambda f: one_host(f, realtime)),
            ("real-time split subnet", lambda f: split(f, "subnet", realtime))]
    for rep in range(1, args.repeat + 1):
        for name, run in plan:
            while QUIET.exists():
                time.sleep(30)
            folder = args.out / f"{name.replace(' ', '-')}-{rep}"
            before = _load()
            run(folder)
            print(json.dumps({"run": name, "repeat": rep, **_summary(folder),
                              "load": [before, _load()]}), flush=True)
    return 0


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main())
