"""env/fastdds.xml keeps Fast DDS's event thread off the per-message path (issue 18).

A reliable writer in one process sends 1 000 samples to a reader in another, paced by the
reader's own count (no sleeps). Each process reports how often its Fast DDS event threads
(``dds.ev.*``) woke (voluntary context switches) while the samples flowed. With Fast DDS's
defaults both wake about once per sample: the writer for its NACK-suppression timer (duration
0), the reader to answer the heartbeat that a full keep-last history piggybacks on every sample.
With the project's profile both wake a few times per heartbeat period instead. The control case
(the profile without those two settings) shows that the count measures what the profile is for.
"""
import re
import sys
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration

SAMPLES = 1000
WINDOW = 10  # samples in flight before the writer waits for the reader's count

COMMON = r"""
import os, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32
from ulpes_common.topics import graph_qos, subscription_qos
STATUS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
SAMPLES, WINDOW = {SAMPLES}, {WINDOW}

def event_thread_wakeups():
    total = 0
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/comm") as f:
            if not f.read().startswith("dds.ev"):
                continue
        with open(f"/proc/self/task/{tid}/status") as f:
            total += int(next(l for l in f if l.startswith("voluntary_ctxt_switches")).split()[1])
    return total

rclpy.init()
deadline = time.monotonic() + 60
""".replace("{SAMPLES}", str(SAMPLES)).replace("{WINDOW}", str(WINDOW))

WRITER = COMMON + r"""
node = rclpy.create_node("profile_probe_writer")
# The graph's per-step QoS (reliable, transient-local, keep-last), with a history that is full
# after 100 samples, as the graph's (1 000) is after one simulated second.
pub = node.create_publisher(UInt32, "/ulpes/test/probe", graph_qos(100))
heard = [-1]
node.create_subscription(UInt32, "/ulpes/test/probe_count", lambda m: heard.append(m.data),
                         STATUS_QOS)

def spin_until(cond):
    while not cond() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return cond()

assert spin_until(lambda: pub.get_subscription_count() > 0 and heard[-1] == 0), "no reader"
before, t0 = event_thread_wakeups(), time.monotonic()
for k in range(SAMPLES):
    pub.publish(UInt32(data=k))
    if (k + 1) % WINDOW == 0:
        assert spin_until(lambda: heard[-1] >= k + 1), f"reader stuck at {heard[-1]}"
print("writer_event_wakeups", event_thread_wakeups() - before, "seconds",
      time.monotonic() - t0, flush=True)
rclpy.shutdown()
"""

READER = COMMON + r"""
node = rclpy.create_node("profile_probe_reader")
count = node.create_publisher(UInt32, "/ulpes/test/probe_count", STATUS_QOS)
got = []
start = []

def on_sample(m):
    if not got:
        start.extend((event_thread_wakeups(), time.monotonic()))
    got.append(m.data)
    if len(got) % WINDOW == 0:
        count.publish(UInt32(data=len(got)))

sub = node.create_subscription(UInt32, "/ulpes/test/probe", on_sample,
                               subscription_qos(SAMPLES))
announced = False
while len(got) < SAMPLES and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
    if not announced and sub.get_publisher_count() > 0:
        count.publish(UInt32(data=0))  # our side matched: the writer may start
        announced = True
print("reader_event_wakeups", event_thread_wakeups() - start[0], "seconds",
      time.monotonic() - start[1], "samples", len(got),
      "in_order", got == list(range(SAMPLES)), flush=True)
# the writer waits for the last count: stay until it has gone
end = time.monotonic() + 10
while count.get_subscription_count() > 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
rclpy.shutdown()
"""


# Fast DDS's readers answer heartbeats after heartbeatResponseDelay (5 ms), which folds a burst of
# heartbeats into one answer; at 0 the reader's event thread wakes once per heartbeat it gets,
# so the count shows how many heartbeats the writer sent. Both cases add it.
PROBE_READER = """<data_reader profile_name="probe_reader" is_default_profile="true">
    <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
  </data_reader>
</profiles>"""


def _profile(tmp_path: Path, control: bool) -> dict:
    """env/fastdds.xml (or, for the control, it without the two per-message settings) plus
    PROBE_READER, as the environment of a process."""
    text = (REPO / "env" / "fastdds.xml").read_text()
    if control:
        text = re.sub(r"<qos>.*?</qos>", "", text, flags=re.S)
        text = re.sub(r"<nackSupressionDuration>.*?</nackSupressionDuration>", "", text)
        body = text.split("-->")[-1]
        assert "heartbeat_piggyback" not in body and "nackSupression" not in body, body
    text = text.replace("</profiles>", PROBE_READER)
    path = tmp_path / ("control.xml" if control else "profile.xml")
    path.write_text(text)
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}


def _wakeups(processes, env) -> tuple[tuple[int, float], tuple[int, float]]:
    """(wake-ups, seconds) of the writer's and of the reader's event threads."""
    reader = processes.start([sys.executable, "-c", READER], env)
    writer = processes.start([sys.executable, "-c", WRITER], env)
    writer_out, _ = writer.communicate(timeout=90)
    reader_out, _ = reader.communicate(timeout=30)
    assert writer.returncode == 0, writer_out
    assert reader.returncode == 0, reader_out
    assert f"samples {SAMPLES} in_order True" in reader_out, reader_out
    found = [re.search(rf"{side}_event_wakeups (\d+) seconds ([0-9.]+)", out)
             for side, out in (("writer", writer_out), ("reader", reader_out))]
    return tuple((int(m.group(1)), float(m.group(2))) for m in found)


def test_the_profile_keeps_the_event_threads_off_the_per_sample_path(processes, ros_env,
                                                                     tmp_path):
    """With env/fastdds.xml neither side's event threads wake once per sample (measured: writer
    ~100, reader ~60 times for 1 000 samples; 2 400-2 900 and 1 000-1 170 without the two
    settings), and every sample still arrives, in order."""
    env = dict(ros_env, **_profile(tmp_path, control=False))
    counts = _wakeups(processes, env)
    for side, (wakeups, seconds) in zip(("writer", "reader"), counts, strict=True):
        # timers and 50 ms heartbeats: ~100 a second, however many samples (on a loaded
        # machine the same 1 000 samples take longer, hence the per-second allowance)
        assert wakeups < SAMPLES / 10 + 150 * seconds, \
            f"{side}'s event threads woke {wakeups} times in {seconds:.2f} s"


def test_without_the_two_settings_the_event_threads_wake_per_sample(processes, ros_env,
                                                                     tmp_path):
    """The control: the same exchange under the profile without nackSupressionDuration and
    disable_heartbeat_piggyback (Fast DDS's defaults for both)."""
    env = dict(ros_env, **_profile(tmp_path, control=True))
    counts = _wakeups(processes, env)
    for side, (wakeups, seconds) in zip(("writer", "reader"), counts, strict=True):
        assert wakeups > SAMPLES / 4, \
            f"{side}'s event threads woke only {wakeups} times in {seconds:.2f} s"
