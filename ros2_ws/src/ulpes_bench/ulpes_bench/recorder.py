"""``bench.py recorder``: what the recorder sustains (``python3 scripts/bench.py recorder
[--rates ...]``).

Starts the recorder as a subprocess (own ROS domain, localhost) and publishes the graph's
per-step mix from this process at a paced step rate: /clock, both joint states, Interaction,
JointTorqueCommand, AssistReference, InnerLoopState (7 messages per step). For each rate it
reports messages published, messages in the bag, the recorder's CPU share (user+system time of
its process / wall time) and its largest queue backlog.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MIX = 7  # messages per step


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_rate(steps_per_s: float, seconds: float, domain: int, workdir: Path) -> dict:
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ulpes_common import topics
    from ulpes_msgs.msg import AssistReference, InnerLoopState, Interaction, JointTorqueCommand
    from ulpes_record.bag_reader import Bag

    bag_dir = workdir / f"bench_{int(steps_per_s)}"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    rec = subprocess.Popen([sys.executable, "-m", "ulpes_record.recorder_node", "--ros-args",
                            "-p", f"bag.output_dir:={bag_dir}", "-p", "use_sim_time:=true"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("bench_publisher", context=ctx)
    try:
        qos = topics.graph_qos()
        pubs = [(node.create_publisher(Clock, topics.CLOCK, qos), Clock()),
                (node.create_publisher(JointState, topics.EXO_JOINT_STATES, qos),
                 JointState(name=list(topics.EXO_JOINT_NAMES), position=[0.1, 0.2],
                            velocity=[0.0, 0.0], effort=[0.0, 0.0])),
                (node.create_publisher(JointState, topics.PATIENT_JOINT_STATES, qos),
                 JointState(name=list(topics.PATIENT_JOINT_NAMES), position=[0.1, 0.2],
                            velocity=[0.0, 0.0], effort=[0.0, 0.0])),
                (node.create_publisher(Interaction, topics.INTERACTION, qos), Interaction()),
                (node.create_publisher(JointTorqueCommand, topics.TORQUE_COMMAND, qos),
                 JointTorqueCommand()),
                (node.create_publisher(AssistReference, topics.ASSIST_REFERENCE, qos),
                 AssistReference()),
                (node.create_publisher(InnerLoopState, topics.INNER_STATE, qos),
                 InnerLoopState(law="uptac"))]
        deadline = time.monotonic() + 20
        while any(p.get_subscription_count() == 0 for p, _ in pubs):
            if time.monotonic() > deadline or rec.poll() is not None:
                raise RuntimeError("the recorder did not subscribe")
            time.sleep(0.05)
        time.sleep(0.3)
        cpu0, t0 = _cpu_seconds(rec.pid), time.perf_counter()
        n_steps = int(steps_per_s * seconds)
        for k in range(n_steps):
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
            for pub, msg in pubs:
                stamp = msg.clock if isinstance(msg, Clock) else msg.header.stamp
                stamp.sec, stamp.nanosec = sec, nsec
                pub.publish(msg)
            while time.perf_counter() - t0 < (k + 1) / steps_per_s:
                pass
        publish_wall = time.perf_counter() - t0
        # Wait until the recorder has nothing left to do (its CPU time stops growing).
        last = _cpu_seconds(rec.pid)
        while True:
            time.sleep(0.3)
            now = _cpu_seconds(rec.pid)
            if now - last < 0.02:
                break
            last = now
        cpu, wall = _cpu_seconds(rec.pid) - cpu0, time.perf_counter() - t0
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    rec.send_signal(signal.SIGINT)
    rec.wait(60)
    bag = Bag(bag_dir)
    recorded = sum(bag.topics[t].count for t in (
        topics.CLOCK, topics.EXO_JOINT_STATES, topics.PATIENT_JOINT_STATES, topics.INTERACTION,
        topics.TORQUE_COMMAND, topics.ASSIST_REFERENCE, topics.INNER_STATE) if t in bag.topics)
    return {"target_msgs_per_s": steps_per_s * MIX,
            "published": n_steps * MIX, "recorded": recorded,
            "achieved_msgs_per_s": round(n_steps * MIX / publish_wall),
            "recorder_cpu_share": round(cpu / wall, 3),
            "recorder_cpu_us_per_msg": round(cpu / (n_steps * MIX) * 1e6, 1),
            "max_queue_backlog": int(bag.recording_info.get("max_queue_backlog", -1))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench.py recorder",
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument("--rates", default="1000,2000,4000", help="steps per second (x7 messages)")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--domain", type=int, default=67)
    args = ap.parse_args(argv)
    workdir = Path(tempfile.mkdtemp(prefix="ulpes_bench_"))
    try:
        for rate in (float(r) for r in args.rates.split(",")):
            print(json.dumps(run_rate(rate, args.seconds, args.domain, workdir)), flush=True)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
