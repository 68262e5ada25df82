"""``bench.py bag``: one bag read by ulpes_record's reader and by three independent readers (the
anchors) side by side, in one process: ``python3 scripts/bench.py bag BAG``.

Make a 40 s bag first: ``python3 scripts/run_sim.py --no-plots --out /tmp/bag40`` (BAG is then
``/tmp/bag40/bag``).

What is timed, for the per-step topics (``metrics.PER_STEP_TOPICS``, one message a step each):

* ours: ``Bag(BAG).columns(topics)`` on a new Bag each repetition (summary, message indexes,
  decompression, every field of every message to numpy columns);
* the anchors, decoding every message of the same topics to message objects (not yet columns:
  the least any use of them costs): ``rosbags`` (``AnyReader`` + ``deserialize``), ``mcap`` +
  ``mcap-ros2-support`` (``iter_decoded_messages``), ``small-mcap`` + ``mcap-ros2-support-fast``
  (``read_message_decoded``, each message's ``decoded_message``);
* ``compute_metrics`` and ``write_plots`` on a new Bag each, and the two on one Bag (what a run
  does: the figures reuse what the metrics read).

An anchor missing from the environment is installed with pip into a side folder
(``--anchors-dir``; never into the project's environment) and imported from there after the
environment's own packages; one that cannot be installed is skipped, and the output says so.
"""
from __future__ import annotations

import argparse
import gc
import importlib
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

#: name -> (pip packages, modules that must import)
ANCHORS = {
    "rosbags": (("rosbags",), ("rosbags.highlevel",)),
    "mcap+mcap-ros2-support": (("mcap", "mcap-ros2-support"), ("mcap.reader", "mcap_ros2.decoder")),
    "small-mcap+mcap-ros2-support-fast": (("small-mcap", "mcap-ros2-support-fast"),
                                          ("small_mcap", "mcap_ros2_support_fast")),
}


def _importable(modules) -> bool:
    try:
        for name in modules:
            importlib.import_module(name)
    except ImportError:
        return False
    return True


def ensure_anchors(folder: Path | None, install: bool = True) -> dict[str, str | None]:
    """Per anchor: None if it imports (installing it into ``folder`` if need be), else why not.
    ``folder`` goes at the end of sys.path: the environment's own packages win."""
    if folder is not None and folder.is_dir() and str(folder) not in sys.path:
        sys.path.append(str(folder))
    status: dict[str, str | None] = {}
    for name, (packages, modules) in ANCHORS.items():
        if _importable(modules):
            status[name] = None
            continue
        if not install or folder is None:
            status[name] = "not installed (--no-install)"
            continue
        folder.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--target",
                               str(folder), "--no-warn-script-location", *packages],
                              capture_output=True, text=True)
        if str(folder) not in sys.path:
            sys.path.append(str(folder))
        importlib.invalidate_caches()
        if proc.returncode == 0 and _importable(modules):
            status[name] = None
        else:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["import failed"]
            status[name] = f"could not be installed: {tail[0]}"
    return status


# --- the readers ---------------------------------------------------------------------------------
def read_ours(bag: Path, topics) -> int:
    from ulpes_record.bag_reader import Bag

    cols = Bag(bag).columns(list(topics))
    return sum(len(c.get("log_time", ())) for c in cols.values())


def read_rosbags(bag: Path, topics) -> int:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 0
    # The types come from the definitions stored in the bag (as for our reader).
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        connections = [c for c in reader.connections if c.topic in set(topics)]
        for connection, _t, raw in reader.messages(connections=connections):
            reader.deserialize(raw, connection.msgtype)
            n += 1
    return n


def read_mcap(bag: Path, topics) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from ulpes_record.bag_reader import find_mcap

    n = 0
    with open(find_mcap(bag), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _item in reader.iter_decoded_messages(topics=list(topics), log_time_order=False):
            n += 1
    return n


def read_small_mcap(bag: Path, topics) -> int:
    from mcap_ros2_support_fast import DecoderFactory
    from small_mcap import include_topics, read_message_decoded

    from ulpes_record.bag_reader import find_mcap

    n = 0
    with open(find_mcap(bag), "rb") as f:
        for message in read_message_decoded(f, should_include=include_topics(list(topics)),
                                            decoder_factories=[DecoderFactory()]):
            message.decoded_message  # noqa: B018 (decoding is what is timed)
            n += 1
    return n


READERS: dict[str, Callable[[Path, tuple], int]] = {
    "rosbags": read_rosbags,
    "mcap+mcap-ros2-support": read_mcap,
    "small-mcap+mcap-ros2-support-fast": read_small_mcap,
}


def _timed(fn, *args) -> tuple[float, object]:
    gc.collect()
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def bench(bag: Path, repeat: int = 3, anchors_dir: Path | None = None, install: bool = True,
          anchors: bool = True, plots: bool = True) -> dict:
    from ulpes_record.bag_reader import Bag
    from ulpes_record.metrics import PER_STEP_TOPICS, compute_metrics

    topics = tuple(PER_STEP_TOPICS)
    result: dict = {"bag": str(bag), "topics": list(topics),
                    "bag_mib": round(Bag(bag).mcap_path.stat().st_size / 2**20, 1)}
    times, counts = [], set()
    for _ in range(max(1, repeat)):
        dt, n = _timed(read_ours, bag, topics)
        times.append(dt)
        counts.add(n)
    messages = counts.pop() if len(counts) == 1 else None
    result["messages"] = messages
    result["ours"] = {"best_s": min(times), "median_s": sorted(times)[len(times) // 2],
                      "messages_per_s": messages / min(times) if messages else None}
    result["anchors"] = {}
    if anchors:
        status = ensure_anchors(anchors_dir, install)
        for name, reader in READERS.items():
            if status[name] is not None:
                result["anchors"][name] = {"skipped": status[name]}
                continue
            dt, n = _timed(reader, bag, topics)
            result["anchors"][name] = {"s": dt, "messages": n, "messages_per_s": n / dt}
    ran = [a["s"] for a in result["anchors"].values() if "s" in a]
    result["speedup_vs_fastest_anchor"] = min(ran) / result["ours"]["best_s"] if ran else None
    dt, _ = _timed(compute_metrics, Bag(bag))
    result["compute_metrics_s"] = dt
    if plots:
        from ulpes_record.plots import write_plots

        with tempfile.TemporaryDirectory() as tmp:
            dt, files = _timed(write_plots, Bag(bag), Path(tmp) / "cold")
            result["write_plots_s"] = dt
            result["figures"] = len(files)
            one = Bag(bag)
            t0 = time.perf_counter()
            compute_metrics(one)
            write_plots(one, Path(tmp) / "warm")
            result["metrics_then_plots_one_bag_s"] = time.perf_counter() - t0
    return result


def format_result(r: dict) -> str:
    lines = [f"bag {r['bag']} ({r['bag_mib']} MiB), {r['messages']} messages on "
             f"{len(r['topics'])} per-step topics"]
    ours = r["ours"]
    rate = f"{ours['messages_per_s']:,.0f}" if ours["messages_per_s"] else "?"
    lines.append(f"  {'ulpes_record Bag.columns (to columns)':46s} {ours['best_s']:8.3f} s "
                 f"(median {ours['median_s']:.3f})  {rate:>12s} msg/s")
    for name, a in r["anchors"].items():
        label = f"{name} (to objects)"
        if "skipped" in a:
            lines.append(f"  {label:46s} skipped: {a['skipped']}")
        else:
            lines.append(f"  {label:46s} {a['s']:8.3f} s  {a['messages_per_s']:>12,.0f} msg/s"
                         + ("" if a["messages"] == r["messages"] else
                            f"  ({a['messages']} messages!)"))
    if r["speedup_vs_fastest_anchor"]:
        lines.append(f"  ours vs the fastest anchor: {r['speedup_vs_fastest_anchor']:.1f}x")
    lines.append(f"  compute_metrics (new Bag)                    {r['compute_metrics_s']:8.3f} s")
    if "write_plots_s" in r:
        lines.append(f"  write_plots (new Bag, {r['figures']} figures)            "
                     f"{r['write_plots_s']:8.3f} s")
        lines.append(f"  compute_metrics + write_plots on one Bag     "
                     f"{r['metrics_then_plots_one_bag_s']:8.3f} s")
    lines.append(f"  load average before: {r.get('load_before', '?')}, after: "
                 f"{r.get('load_after', '?')}")
    return "\n".join(lines)


#: Where a missing anchor is installed (``pip --target``), never the project's environment.
ANCHORS_DIR = Path(sys.prefix) / "bench-anchors"


def main(argv=None, default_anchors_dir: Path | None = None) -> int:
    from .common import finish, stamp

    default_anchors_dir = default_anchors_dir or ANCHORS_DIR
    ap = argparse.ArgumentParser(prog="bench.py bag", description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path, help="bag folder or .mcap (e.g. a 40 s run's bag)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of our read (best shown)")
    ap.add_argument("--anchors-dir", type=Path, default=default_anchors_dir,
                    help="side folder for the anchors pip installs (default: %(default)s)")
    ap.add_argument("--no-install", action="store_true", help="skip anchors that are missing")
    ap.add_argument("--no-anchors", action="store_true", help="time our reader only")
    ap.add_argument("--no-plots", action="store_true", help="do not time write_plots")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    head = stamp("bag", argv)
    r = bench(args.bag, args.repeat, args.anchors_dir, not args.no_install,
              not args.no_anchors, not args.no_plots)
    r = {**finish(head), **r}
    r["load_before"], r["load_after"] = (" ".join(map(str, r["load_average"][k]))
                                         for k in ("start", "end"))
    print(format_result(r))
    if args.json:
        args.json.write_text(json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
