"""``bench.py controllers``: the inner-loop controller, microseconds per control step, per law.

    python3 scripts/bench.py controllers [--duration 3] [--repeat 3] [--laws uptac ipd ...]

Runs ``InnerLoopController.update`` (admittance + TDE + law + saturation + auxiliary system) in
closed loop with the double-integrator-plus-disturbance plant of
ros2_ws/src/ulpes_control/test/test_inner_loop_closed_loop.py (theta'' = F(t) + tau/J, J = 1.2,
semi-implicit Euler at 1 kHz) and times only the update calls. Two scenarios: ``nominal``
(starts at rest on the reference) and ``saturating`` (0.05 rad initial error: the torque
saturates and UPTAC integrates its auxiliary system on substeps). Prints the median over the
repeats of the mean, median and 99th-percentile step time, and the mean |e| after T_d = 0.5 s.
A benchmark, not a test: numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

H = 0.001
INERTIA = 1.2
SCENARIOS = {"nominal": (0.0, 0.0), "saturating": (0.05, -0.05)}


def patient(t):
    w = 2 * math.pi / 3
    return ((0.3 * math.sin(w * t), 0.2 * math.cos(w * t)),
            (0.3 * w * math.cos(w * t), -0.2 * w * math.sin(w * t)))


def run(law, duration, initial_error):
    """One closed-loop run; (mean, median, p99 µs a step, mean |e| after T_d per joint)."""
    from ulpes_control.inner_loop import InnerLoopController

    ctrl = InnerLoopController({"law": law})
    pos, vel = patient(0.0)
    x = [pos[0] + initial_error[0], pos[1] + initial_error[1]]
    v = list(vel)
    applied = (0.0, 0.0)
    times, errors = [], []
    clock = time.perf_counter
    for k in range(int(round(duration / H)) + 1):
        t = k * H
        p, pv = patient(t)
        tau_da = (2.0 * math.sin(1.3 * t), math.cos(0.9 * t))
        start = clock()
        out = ctrl.update(t, x, v, applied, p, pv, tau_da)
        times.append(clock() - start)
        if t > 0.5:
            errors.append(out.tracking_error)
        f = (3.0 * math.sin(2 * t) + 2.0 * math.cos(3.3 * t), -2.0 * math.sin(1.7 * t) + 1.5)
        for j in range(2):
            v[j] += H * (f[j] + out.torque_saturated[j] / INERTIA)
            x[j] += H * v[j]
        applied = out.torque_saturated
    times.sort()
    mean_us = 1e6 * sum(times) / len(times)
    median_us = 1e6 * times[len(times) // 2]
    p99_us = 1e6 * times[int(0.99 * (len(times) - 1))]
    mean_err = [sum(abs(e[j]) for e in errors) / len(errors) if errors else float("nan")
                for j in range(2)]  # nan: the run ended before T_d
    return mean_us, median_us, p99_us, mean_err


def main(argv=None) -> int:
    from ulpes_control.laws import available_laws

    ap = argparse.ArgumentParser(prog="bench.py controllers", description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per law and scenario")
    ap.add_argument("--laws", nargs="*", default=list(available_laws()))
    args = ap.parse_args(argv)
    print(f"{'law':10s} {'scenario':11s} {'mean':>7s} {'median':>7s} {'p99':>7s}  (us/step)   "
          "mean |e| after T_d [shoulder, elbow] rad")
    for law in args.laws:
        for name, e0 in SCENARIOS.items():
            runs = [run(law, args.duration, e0) for _ in range(args.repeat)]
            mean_us, median_us, p99_us = (statistics.median(r[i] for r in runs) for i in range(3))
            err = runs[-1][3]
            print(f"{law:10s} {name:11s} {mean_us:7.1f} {median_us:7.1f} {p99_us:7.1f}"
                  f"              [{err[0]:.2e}, {err[1]:.2e}]")
    return 0
