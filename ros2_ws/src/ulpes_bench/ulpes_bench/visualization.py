"""``bench.py visualization``: micro-benchmark of the plant's visual topics
(``ulpes_sim.visualization``), one process.

    python3 scripts/bench.py visualization [--updates N] [--repeat R] [--subscribed]

Prints the median over R runs of µs per visual update (fill and publish /tf and the markers),
µs per skipped step (the decimation test of the other steps) and the average per plant step at
the default 50 Hz (= one update every 20 steps at Δ = 1 ms). ``--subscribed`` adds a subscriber
in the same process, so the middleware really delivers (as with a recorder or the live view).
A benchmark, never a test.
"""
from __future__ import annotations

import argparse
import statistics
import time

EVERY = 20  # one visual update in 20 plant steps at the default 50 Hz


def main(argv=None) -> int:
    import rclpy
    from rclpy.node import Node

    from ulpes_sim.plant_model import Plant
    from ulpes_sim.visualization import VISUALIZATION_PARAMS, PlantVisualization

    ap = argparse.ArgumentParser(prog="bench.py visualization",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--subscribed", action="store_true")
    args = ap.parse_args(argv)
    rclpy.init()
    node = Node("bench_visualization")
    params = {s.name: s.default for s in VISUALIZATION_PARAMS}
    with Plant() as plant:
        vis = PlantVisualization(node, plant, params)
        if args.subscribed:
            from tf2_msgs.msg import TFMessage
            from visualization_msgs.msg import MarkerArray

            from ulpes_common import topics
            node.create_subscription(TFMessage, topics.TF, lambda m: None, 10, raw=True)
            node.create_subscription(MarkerArray, topics.VISUALIZATION_MARKERS, lambda m: None,
                                     10, raw=True)
        rec = plant.apply_and_step((1.0, 0.5), (-0.5, 1.05), (0.0, 0.0))
        update, skip = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for i in range(args.updates):
                vis.after_step(EVERY * (i + 1), rec, None)
            update.append((time.perf_counter() - t0) / args.updates * 1e6)
            t0 = time.perf_counter()
            for i in range(args.updates * 10):
                vis.after_step(EVERY * i + 1, rec, None)
            skip.append((time.perf_counter() - t0) / (args.updates * 10) * 1e6)
    u, s = statistics.median(update), statistics.median(skip)
    print(f"visual update (/tf + markers, fill and publish): {u:7.1f} µs  "
          f"(median of {args.repeat} x {args.updates})")
    print(f"skipped step (decimation test):                  {s:7.2f} µs")
    print(f"average per plant step at 50 Hz (1 in {EVERY}):       "
          f"{(u + (EVERY - 1) * s) / EVERY:7.1f} µs")
    node.destroy_node()
    rclpy.shutdown()
    return 0
