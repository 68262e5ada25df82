#!/usr/bin/env python3
"""Inspect a ULPES-Sim bag (a recorded run), with no ROS graph running; works on copied bags.

    python3 scripts/inspect_bag.py info BAG              topics, types, counts, duration, scenario
                                                         (and the messages that do not decode)
    python3 scripts/inspect_bag.py metrics BAG [--json]  the run summary (ulpes_record.metrics)
    python3 scripts/inspect_bag.py export BAG --topic T [--out F.csv]
                                                         one topic as CSV, flattened field names
                                                         (--out F.parquet: Parquet, with pyarrow)
    python3 scripts/inspect_bag.py plot BAG [--out DIR]  the PNG figures (default BAG/../plots)
    python3 scripts/inspect_bag.py repair BAG OUT        rewrite a crash-truncated bag as complete
    python3 scripts/inspect_bag.py animate BAG [--out run.gif|run.mp4] [--speed X] [--from T --to T]
                                                        the arms in the plane (ulpes_record.animate)

BAG is a bag folder (metadata.yaml + .mcap) or an .mcap file.
"""
import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

_bootstrap.ensure()
USAGE = __doc__


def _open(path: str):
    from ulpes_record.bag_reader import Bag
    try:
        return Bag(path)
    except FileNotFoundError as exc:
        raise SystemExit(f"inspect_bag: {exc}") from None


def cmd_info(args) -> int:
    bag = _open(args.bag)
    s = bag.summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"bag:       {s['path']}")
    state = "complete" if s["complete"] else "TRUNCATED: " + s.get("truncation", "")
    print(f"file:      {s['file']}  ({state})")
    print(f"written by {s['library']}")
    if s["start_s"] is not None:
        print(f"time:      {s['start_s']:.3f} .. {s['end_s']:.3f} s (sim), "
              f"duration {s['duration_s']:.3f} s")
    print(f"messages:  {s['message_count']}")
    run = s["run_info"]
    print(f"scenario:  {s['scenario_name'] or run.get('scenario', '-')}")
    for key in ("law", "seed", "duration", "command", "started_at"):
        if key in run:
            print(f"  {key + ':':11s}{run[key]}")
    rec = s["recording"]
    if rec.get("real_time_factor"):
        print(f"  {'rtf:':11s}{rec['real_time_factor']} (sim s per wall s, from /clock)")
    if s["attachments"]:
        print("attachments: " + ", ".join(f"{n} ({b} B)" for n, b in s["attachments"].items()))
    width = max((len(t) for t in s["topics"]), default=5)
    type_width = max((len(v["type"]) for v in s["topics"].values()), default=4)
    print(f"\n{'topic':{width}s}  {'type':{type_width}s}  {'count':>8s}")
    for topic, v in sorted(s["topics"].items()):
        print(f"{topic:{width}s}  {v['type']:{type_width}s}  {v['count']:8d}")
    if s.get("undecodable"):  # stored as they came (an outside publisher's), read as no message
        print("\nmessages that do not decode (counted above, left out of the columns):")
        for topic, n in sorted(s["undecodable"].items()):
            print(f"{topic:{width}s}  {n:8d}")
    return 0


def cmd_metrics(args) -> int:
    from ulpes_record.metrics import compute_metrics, format_metrics
    m = compute_metrics(_open(args.bag))
    print(json.dumps(m, indent=2) if args.json else format_metrics(m))
    return 0


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def _texts(column) -> list[str]:
    """A column's CSV cells. A numeric column's values are Python floats, ints and bools, whose
    str is _cell's; an object column keeps _cell (its values may be of any type)."""
    values = column.tolist()
    return list(map(_cell if column.dtype == object else str, values))


def _write_parquet(cols: dict, path: str) -> None:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise SystemExit("inspect_bag: Parquet needs pyarrow, which is not installed here "
                         "(pip install pyarrow); --out FILE.csv needs nothing") from None
    table = pyarrow.table({name: pyarrow.array(column.tolist() if column.dtype == object
                                               else column) for name, column in cols.items()})
    pyarrow.parquet.write_table(table, path)


def cmd_export(args) -> int:
    bag = _open(args.bag)
    if args.topic not in bag.topics:
        raise SystemExit(f"inspect_bag: no topic {args.topic!r} in the bag (have: "
                         + ", ".join(sorted(bag.topics)) + ")")
    cols = bag.columns([args.topic])[args.topic]
    names = list(cols)
    rows = len(cols["log_time"]) if cols else 0
    if args.out and args.out.endswith(".parquet"):
        _write_parquet(cols, args.out)
    else:
        out = open(args.out, "w", newline="") if args.out else sys.stdout
        try:
            writer = csv.writer(out)
            writer.writerow(names)
            # Column by column to text, then every row in one call (the rows are never
            # Python lists built one by one).
            writer.writerows(zip(*[_texts(cols[n]) for n in names], strict=True))
        finally:
            if args.out:
                out.close()
    if args.out:
        print(f"wrote {rows} rows x {len(names)} columns to {args.out}", file=sys.stderr)
    return 0


def cmd_plot(args) -> int:
    from ulpes_record.plots import write_plots
    bag = _open(args.bag)
    out = Path(args.out) if args.out else (bag.path.parent / f"{bag.path.stem}_plots")
    files = write_plots(bag, out)
    for f in files:
        print(f)
    if not files:
        print("inspect_bag: no figure could be drawn (the control topics are missing)",
              file=sys.stderr)
    return 0


def cmd_repair(args) -> int:
    from ulpes_record.bag_reader import repair
    src = _open(args.bag)
    dst = repair(src.path, args.out)
    print(f"{dst}: {_open(str(dst)).message_count} messages "
          f"({'was truncated' if src.truncated else 'source was already complete'})")
    return 0


def cmd_animate(args) -> int:
    from ulpes_record.animate import AnimationError, animate
    _open(args.bag)  # a clear error for a path that is no bag
    try:
        out, frames = animate(args.bag, args.out, speed=args.speed, t_from=args.t_from,
                              t_to=args.t_to, fps=args.fps, dpi=args.dpi, size=args.size,
                              progress=not args.quiet)
    except AnimationError as exc:
        raise SystemExit(f"inspect_bag: {exc}") from None
    rate = f" at {args.fps:g} fps" if frames > 1 else ""
    print(f"{out}: {frames} frame{'s' if frames > 1 else ''}{rate} "
          f"({out.stat().st_size / 2**20:.2f} MiB)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="inspect_bag.py", description=USAGE.strip().splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(USAGE.strip().splitlines()[2:]))
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="topics, types, counts, duration, scenario")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("metrics", help="the run summary")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)
    p = sub.add_parser("export", help="one topic as CSV")
    p.add_argument("bag")
    p.add_argument("--topic", required=True)
    p.add_argument("--out", help="CSV file (default: stdout), or a .parquet file (needs pyarrow)")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("plot", help="PNG figures")
    p.add_argument("bag")
    p.add_argument("--out", help="folder for the PNGs")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("repair", help="rewrite a truncated bag as a complete one")
    p.add_argument("bag")
    p.add_argument("out")
    p.set_defaults(func=cmd_repair)
    p = sub.add_parser("animate", help="an animation of the arms (GIF, or MP4 with ffmpeg)")
    p.add_argument("bag")
    p.add_argument("--out", default="run.gif",
                   help="run.gif (default), run.mp4 (needs ffmpeg), "
                        "or frame.png (one still at --from)")
    p.add_argument("--speed", type=float, default=1.0, help="sim seconds per second (default 1)")
    p.add_argument("--from", dest="t_from", type=float, default=None, help="start, s sim")
    p.add_argument("--to", dest="t_to", type=float, default=None, help="end, s sim")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    p.add_argument("--dpi", type=float, default=80.0, help="resolution (default 80)")
    p.add_argument("--size", type=float, default=5.0, help="figure size, inches (default 5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_animate)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # e.g. `export ... | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
