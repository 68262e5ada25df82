"""``bench.py plant``: micro-benchmark of the plant step (``ulpes_sim.plant_model.Plant``),
headless.

    python3 scripts/bench.py plant [--steps N] [--repeat R]

Prints the median over R runs of µs per ``apply_and_step`` (+ ``measure``) for the Case 1 and
Case 3 configurations and a few substep counts, the cost without the armature computation
(J_r = 0), and the floor: the same step's pybullet calls alone (``ulpes_sim.bench_physics``: set
4 torques + stepSimulation + read 4 joints, on each of the 4 substeps). The plant step runs 1000×
per second of sim time, so 50 µs = 5 % of real time. A benchmark, never a test.
"""
from __future__ import annotations

import argparse
import statistics
import time

CASES = (
    ("Case 1 defaults (4 substeps, J_r = 1)", {}),
    ("Case 3 (masses, tremor, noise)", None),  # the plant model's CASE3_OVERRIDES
    ("3 substeps", {"physics.substeps": 3}),
    ("8 substeps", {"physics.substeps": 8}),
    ("4 substeps, J_r = 0 (no armature calls)", {"exo.armature": (0.0, 0.0)}),
)


def time_plant(params, steps: int) -> float:
    """µs per ``apply_and_step`` + ``measure`` of a plant with ``params``."""
    from ulpes_sim.plant_model import Plant

    with Plant(params) as plant:
        qd, dqd = (-0.5, 1.05), (0.1, 0.0)
        step, measure = plant.apply_and_step, plant.measure
        t0 = time.perf_counter()
        for _ in range(steps):
            step((3.0, 1.0), qd, dqd)
            measure()
        return (time.perf_counter() - t0) / steps * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench.py plant", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000, help="plant steps per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the median is printed")
    args = ap.parse_args(argv)
    from ulpes_common.paramspec import ParameterError
    from ulpes_sim.bench_physics import physics_calls_us
    from ulpes_sim.plant_model import CASE3_OVERRIDES

    print(f"µs per plant step (apply_and_step + measure), median of {args.repeat} × "
          f"{args.steps} steps")
    for name, params in CASES:
        params = CASE3_OVERRIDES if params is None else params
        try:
            runs = [time_plant(params, args.steps) for _ in range(args.repeat)]
        except ParameterError as exc:
            print(f"  {name:45s} rejected: {exc}")
            continue
        print(f"  {name:45s} {statistics.median(runs):7.1f}")
    bare = statistics.median(physics_calls_us(None, args.steps) for _ in range(args.repeat))
    print(f"  {'its pybullet calls alone (the floor)':45s} {bare:7.1f}")
    return 0
