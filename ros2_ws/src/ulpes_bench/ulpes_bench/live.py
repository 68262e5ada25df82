"""``bench.py live``: what the visual topics and the live view cost the lock-step graph:
real-time factor of short recorded Case-1 runs, alternating

    off    plant visualization.rate = 0 (no /tf, markers, description)
    vis    the default (50 Hz of sim time)
    live   the default + run_sim --live, a headless Foxglove client subscribed to every channel
           (served by the recorder; with --no-record: no recorder, the live node serves it)

    python3 scripts/bench.py live [--duration 10] [--repeat 3] [--no-record]

Prints each run's real-time factor and the median per configuration. The machine has 2 cores:
other load moves these numbers, so the configurations are interleaved run by run.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _client(port: int, stop: threading.Event, counts: dict) -> None:
    import websockets

    async def run():
        while not stop.is_set():
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                              subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                await asyncio.sleep(0.2)
        else:
            return
        async with ws:
            subscribed = False
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(msg, bytes):
                    counts["frames"] = counts.get("frames", 0) + 1
                    continue
                m = json.loads(msg)
                if m.get("op") == "advertise" and not subscribed:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in m["channels"]]}))
                    subscribed = True

    asyncio.run(run())


def run_once(kind: str, duration: float, scenario: Path, domain: int, work: Path,
             record: bool, i: int, repo: Path) -> float:
    """One recorded (or ``--no-record``) run_sim of ``kind``; its real-time factor."""
    out = work / f"{kind}-{i}"
    cmd = [sys.executable, str(repo / "scripts" / "run_sim.py"), "--scenario", str(scenario),
           "--duration", str(duration), "--no-plots", "--quiet", "--out",
           str(out), "--domain", str(domain)] + ([] if record else ["--no-record"])
    stop, counts, thread = threading.Event(), {}, None
    if kind == "live":
        port = _free_port()
        cmd += ["--live", str(port)]
        thread = threading.Thread(target=_client, args=(port, stop, counts), daemon=True)
        thread.start()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    stop.set()
    if thread:
        thread.join(5)
    if r.returncode != 0:
        raise SystemExit(f"{kind}: run_sim failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    rtf = json.loads((out / "summary.json").read_text())["real_time_factor"]
    extra = f"  ({counts.get('frames', 0)} frames to the client)" if kind == "live" else ""
    print(f"  {kind:5s} RTF {rtf:.3f}{extra}", flush=True)
    return rtf


def main(argv=None, repo: Path | None = None) -> int:
    from .common import REPO, load_line

    repo = Path(repo or REPO)
    ap = argparse.ArgumentParser(prog="bench.py live", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--domain", type=int, default=88)
    ap.add_argument("--no-record", action="store_true", help="runs without the recorder")
    args = ap.parse_args(argv)
    import yaml

    print(f"bench_live_view: {load_line()}", flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        doc = yaml.safe_load((repo / "scenarios" / "case1.yaml").read_text())
        doc["plant"]["ros__parameters"]["visualization.rate"] = 0.0
        off = work / "case1_vis_off.yaml"
        off.write_text(yaml.safe_dump(doc))
        results = {"off": [], "vis": [], "live": []}
        for i in range(args.repeat):
            for kind in results:
                scenario = off if kind == "off" else repo / "scenarios" / "case1.yaml"
                results[kind].append(run_once(kind, args.duration, scenario, args.domain, work,
                                             not args.no_record, i, repo))
    print(f"median real-time factor over {args.repeat} runs of {args.duration:g} s sim "
          f"({'no recorder' if args.no_record else 'recorded'}):")
    for kind, values in results.items():
        each = ", ".join(f"{v:.3f}" for v in values)
        print(f"  {kind:5s} {statistics.median(values):.3f}   ({each})")
    print(f"({load_line()} at the end)")
    return 0
