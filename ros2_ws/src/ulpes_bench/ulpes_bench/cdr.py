"""``bench.py cdr``: what a per-step message costs published as an rclpy message object and as
the CDR bytes of :mod:`ulpes_common.cdr_messages`, per message type.

Columns, in µs per message (median of ``--repeat`` runs of ``--count`` messages), of the process's
CPU time by default (``--clock cpu``: all its threads, Fast DDS's included; on a shared machine
far steadier than wall time, ``--clock wall``, which also counts the time others had the core):

* ``encode``: the encoder alone (``cdr_messages``; bytes from the per-step values);
* ``fill``: refilling the rclpy message object from the same values, as the nodes do today;
* ``msg/none``, ``bytes/none``: ``publish(msg)`` of a filled object / the bytes sent as the
  graph's ``topics.RawPublisher`` sends them (``topics.raw_sender``), on a topic with no
  subscriber;
* ``msg/1 raw``, ``bytes/1 raw``: the same to one ``raw=True`` subscriber in this process (one
  context, as in the one-process graph), each batch of publishes followed by an EventsExecutor
  taking every message: publish, delivery and take;
* ``bytes/1 local``: ``publish(bytes)`` to no DDS reader plus one in-process reader of the
  one-process graph's queue (``topics.LocalDelivery``), drained after each batch: publish, queue
  and callback, what a hosted reader costs there;
* ``saved``: (fill + msg/1 raw) − (encode + bytes/1 raw), what a node saves per message.

The node runs on its own reserved ROS domain (ulpes_bringup.domains), localhost discovery.
Timings depend on the machine and its load: this is a benchmark, never a test.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import NamedTuple

#: Per-step values of the samples (any finite values: the cost does not depend on them).
PAIR = (0.1234, -0.5678)
POINT = (0.4, -0.1, 0.0)
#: What one step of the graph publishes, by case name (both joint states: 2).
STEP_MIX = {"Clock": 1, "JointState": 2, "Interaction": 1, "AssistReference": 1,
            "JointTorqueCommand": 1, "InnerLoopState": 1}
COLUMNS = ("encode", "fill", "msg/none", "bytes/none", "msg/1 raw", "bytes/1 raw",
           "bytes/1 local", "saved")
BATCH = 500  # publishes between two drains of the subscriber (its history holds them all)


class Case(NamedTuple):
    name: str       # the message type's name
    msg_type: type
    fill: object    # fill(msg, ns): refill the message object as the node does
    encode: object  # encode(ns) -> bytes, with cdr_messages


def cases() -> list[Case]:
    """The graph's per-step messages (and the per-cycle CycleReport), with the values above."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ulpes_common import cdr_messages as cm
    from ulpes_common.topics import EXO_JOINT_NAMES, ns_to_stamp
    from ulpes_msgs.msg import (
        AssistReference,
        CycleReport,
        InnerLoopState,
        Interaction,
        JointTorqueCommand,
    )

    def pair(v):
        return [float(v[0]), float(v[1])]

    def fill_clock(m, ns):
        ns_to_stamp(ns, m.clock)

    def fill_joint_state(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.position, m.velocity, m.effort = pair(PAIR), pair(PAIR), pair(PAIR)

    def fill_interaction(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.assist_torque, m.muscle_torque, m.tremor_torque = pair(PAIR), pair(PAIR), pair(PAIR)
        m.endpoint.x, m.endpoint.y = float(POINT[0]), float(POINT[1])
        m.motor_torque = pair(PAIR)
        m.movement_capability, m.command_accepted = 0.5, True

    def fill_reference(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.cycle, m.cycle_duration, m.cycle_time = 3, 6.0, 1.25
        m.endpoint_desired.x, m.endpoint_desired.y = float(POINT[0]), float(POINT[1])
        m.position = m.velocity = m.acceleration = m.assist_torque = PAIR

    def fill_command(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.effort = PAIR

    inner_pairs = ("reference_position", "reference_velocity", "reference_acceleration",
                   "tracking_error", "funnel_lower", "funnel_upper", "auxiliary",
                   "lumped_estimate", "adaptive_estimate", "torque_unsaturated", "torque_saturated")

    def fill_inner(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.law = "uptac"
        for name in inner_pairs:
            setattr(m, name, PAIR)
        m.shifting = 0.5
        m.funnel_violation = [False, True]

    def fill_cycle(m, ns):
        ns_to_stamp(ns, m.header.stamp)
        m.cycle, m.start_time, m.duration, m.mean_assist = 3, 18.0, 6.0, 42.0
        m.mean_assist_definition, m.next_duration = "share", 5.5

    joint_state = cm.JointStateEncoder(EXO_JOINT_NAMES)
    interaction = cm.InteractionEncoder()
    reference = cm.AssistReferenceEncoder()
    command = cm.JointTorqueCommandEncoder()
    inner = cm.InnerLoopStateEncoder("uptac")
    cycle = cm.CycleReportEncoder("share")
    return [
        Case("Clock", Clock, fill_clock, cm.encode_clock),
        Case("JointState", JointState, fill_joint_state,
             lambda ns: joint_state.encode(ns, PAIR, PAIR, PAIR)),
        Case("Interaction", Interaction, fill_interaction,
             lambda ns: interaction.encode(ns, PAIR, PAIR, PAIR, POINT, PAIR, 0.5, True)),
        Case("AssistReference", AssistReference, fill_reference,
             lambda ns: reference.encode(ns, 3, 6.0, 1.25, POINT, PAIR, PAIR, PAIR, PAIR)),
        Case("JointTorqueCommand", JointTorqueCommand, fill_command,
             lambda ns: command.encode(ns, PAIR)),
        Case("InnerLoopState", InnerLoopState, fill_inner,
             lambda ns: inner.encode(ns, PAIR, PAIR, PAIR, PAIR, PAIR, PAIR, 0.5, PAIR, PAIR,
                                     PAIR, PAIR, PAIR, (False, True))),
        Case("CycleReport", CycleReport, fill_cycle,
             lambda ns: cycle.encode(ns, 3, 18.0, 6.0, 42.0, 5.5)),
    ]


CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}


def measure(case: Case, node, executor, count: int, repeat: int, clock: str = "cpu") -> dict:
    """The columns of one message type (see the module docstring)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ulpes_common.topics import LocalDelivery, RawPublisher, graph_qos, raw_sender

    msg = case.msg_type()
    case.fill(msg, 1_000_000)
    data = case.encode(1_000_000)
    lonely = node.create_publisher(case.msg_type, f"/bench_cdr/none/{case.name}", graph_qos())
    watched = node.create_publisher(case.msg_type, f"/bench_cdr/one/{case.name}", graph_qos())
    received = [0]
    now = CLOCKS[clock]

    def per_call_us(run, n: int) -> float:
        """Median over ``repeat`` runs of ``run(n)``'s time per call, µs."""
        times = []
        for _ in range(repeat):
            t0 = now()
            run(n)
            times.append((now() - t0) / n * 1e6)
        return statistics.median(times)

    def on_bytes(_data: bytes) -> None:
        received[0] += 1

    sub = node.create_subscription(
        case.msg_type, f"/bench_cdr/one/{case.name}", on_bytes,
        QoSProfile(depth=BATCH, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    deadline = time.monotonic() + 10
    while watched.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            raise SystemExit(f"bench_cdr: the subscriber of {case.name} did not match")
        executor.spin_once(timeout_sec=0.01)

    def encode(n):
        enc = case.encode
        for k in range(n):
            enc(k)

    def fill(n):
        f = case.fill
        for k in range(n):
            f(msg, k)

    def sender(pub, item):
        # Bytes as the graph's RawPublisher sends them; message objects through rclpy's wrapper.
        return raw_sender(pub) if isinstance(item, bytes) else pub.publish

    def publish(pub, item):
        def run(n):
            p = sender(pub, item)
            for _ in range(n):
                p(item)
        return run

    def delivered(item):
        def run(n):
            p = sender(watched, item)
            for start in range(0, n, BATCH):
                batch = min(BATCH, n - start)
                target = received[0] + batch
                for _ in range(batch):
                    p(item)
                while received[0] < target:
                    executor.spin_once(timeout_sec=1.0)
        return run

    local = LocalDelivery()
    local_pub = RawPublisher(lonely, [], [on_bytes], local)

    def delivered_locally(n):
        p = local_pub.publish
        for start in range(0, n, BATCH):
            for _ in range(min(BATCH, n - start)):
                p(data)
            local.drain(float("inf"))

    row = {"message": case.name, "bytes": len(data),
           "encode": per_call_us(encode, count * 4),
           "fill": per_call_us(fill, count),
           "msg/none": per_call_us(publish(lonely, msg), count),
           "bytes/none": per_call_us(publish(lonely, data), count),
           "msg/1 raw": per_call_us(delivered(msg), count),
           "bytes/1 raw": per_call_us(delivered(data), count),
           "bytes/1 local": per_call_us(delivered_locally, count)}
    row["saved"] = row["fill"] + row["msg/1 raw"] - row["encode"] - row["bytes/1 raw"]
    node.destroy_subscription(sub)
    node.destroy_publisher(watched)
    node.destroy_publisher(lonely)
    return {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}


def format_table(rows: list[dict]) -> str:
    head = f"{'message':19s} {'bytes':>5s} " + " ".join(f"{c:>11s}" for c in COLUMNS)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['message']:19s} {r['bytes']:5d} "
                     + " ".join(f"{r[c]:11.2f}" for c in COLUMNS))
    return "\n".join(lines)


def step_totals(rows: list[dict]) -> dict:
    """The columns summed over one step's messages (STEP_MIX)."""
    by_name = {r["message"]: r for r in rows}
    return {c: round(sum(by_name[n][c] * k for n, k in STEP_MIX.items() if n in by_name), 2)
            for c in COLUMNS}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="bench.py cdr", description="µs per message of the per-step messages published as "
        "rclpy message objects and as cdr_messages bytes (to no subscriber and to one raw "
        "in-process subscriber), and of the encoding alone.")
    ap.add_argument("--count", type=int, default=5000, help="messages per run (default 5000)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per figure, median (default 5)")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                    help="cpu: the process's CPU time (default); wall: elapsed time")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    import rclpy
    from rclpy.experimental import EventsExecutor

    from ulpes_bringup.domains import reserve_domain

    from .common import finish, load_line, stamp

    print(f"bench_cdr: {args.count} messages x {args.repeat} runs per figure, µs per message "
          f"({args.clock} time); {load_line()}", flush=True)
    with reserve_domain(wait=30.0) as domain:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain.domain)
        node = rclpy.create_node("bench_cdr", context=ctx)
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        rows = []
        try:
            for case in cases():
                rows.append(measure(case, node, executor, args.count, args.repeat, args.clock))
                print(format_table(rows).splitlines()[-1], flush=True)
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    print()
    print(format_table(rows))
    totals = step_totals(rows)
    print(f"{'one step':19s} {'':5s} " + " ".join(f"{totals[c]:11.2f}" for c in COLUMNS)
          + "   (" + ", ".join(f"{k}×{n}" for n, k in STEP_MIX.items()) + ")")
    print(f"({load_line()} at the end)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {**finish(stamp("cdr", argv)), "rows": rows, "step": totals}
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
