"""Two processes exchange a ulpes_msgs type on a private ROS domain, localhost discovery only."""
import sys

import pytest

pytestmark = pytest.mark.integration

# Both sides wait on conditions, never on time: the subscriber says on a latched status topic
# when its reader matched the publisher (a volatile reader matched only by the writer's side
# loses what is sent before its own side matches) and how many messages it has; the publisher
# starts once it hears that, sends in windows of 5 (a depth-10 reader that falls behind would
# drop the oldest) and ends when all 20 are in.
STATUS = r"""
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
STATUS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""

PUBLISHER = STATUS + r"""
import time, rclpy
from std_msgs.msg import UInt32
from ulpes_msgs.msg import JointTorqueCommand
rclpy.init()
node = rclpy.create_node("test_publisher")
from ulpes_common.topics import graph_qos
# Reliable + transient-local, as the graph uses.
pub = node.create_publisher(JointTorqueCommand, "/ulpes/test/command", graph_qos(100))
heard = []
node.create_subscription(UInt32, "/ulpes/test/status", lambda m: heard.append(m.data), STATUS_QOS)
deadline = time.monotonic() + 20

def wait_until(cond):
    while not cond() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return cond()

if wait_until(lambda: pub.get_subscription_count() > 0 and heard):
    for k in range(20):
        msg = JointTorqueCommand()
        msg.header.stamp.sec, msg.header.stamp.nanosec = k, 1000 * k
        msg.effort = [0.5 * k, -0.25 * k]
        pub.publish(msg)
        if (k + 1) % 5 == 0:
            wait_until(lambda: heard[-1] >= k + 1)
rclpy.shutdown()
"""

SUBSCRIBER = STATUS + r"""
import sys, time, rclpy
from std_msgs.msg import UInt32
from ulpes_msgs.msg import JointTorqueCommand
rclpy.init()
node = rclpy.create_node("test_subscriber")
got = []
status = node.create_publisher(UInt32, "/ulpes/test/status", STATUS_QOS)

def on_message(m):
    got.append(m)
    status.publish(UInt32(data=len(got)))

from ulpes_common.topics import graph_qos, subscription_qos
qos = {"graph": graph_qos(100), "volatile": subscription_qos(100), "tutorial": 10}[sys.argv[1]]
sub = node.create_subscription(JointTorqueCommand, "/ulpes/test/command", on_message, qos)
deadline = time.monotonic() + 20
announced = False
while len(got) < 20 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
    if not announced and sub.get_publisher_count() > 0:
        status.publish(UInt32(data=len(got)))  # our side matched: the publisher may start
        announced = True
for m in got:
    print(m.header.stamp.sec, m.header.stamp.nanosec, m.effort[0], m.effort[1])
# the publisher waits for the count of the last window: stay until it has gone
end = time.monotonic() + 10
while got and status.get_subscription_count() > 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
rclpy.shutdown()
"""


@pytest.mark.parametrize("sub_qos", ["graph", "volatile", "tutorial"])
def test_two_processes_exchange_joint_torque_command(processes, ros_env, sub_qos):
    """The graph's transient-local publisher reaches a transient-local, the graph's volatile and
    a tutorial (depth 10) subscriber alike, losing nothing: it publishes only once both sides
    matched."""
    sub = processes.start([sys.executable, "-c", SUBSCRIBER, sub_qos], ros_env)
    pub = processes.start([sys.executable, "-c", PUBLISHER], ros_env)
    out, _ = sub.communicate(timeout=40)
    pub.wait(timeout=20)
    assert sub.returncode == 0, out
    rows = [line.split() for line in out.strip().splitlines() if line and line[0].isdigit()]
    assert len(rows) == 20, out
    for k, row in enumerate(rows):
        assert (int(row[0]), int(row[1])) == (k, 1000 * k)
        assert (float(row[2]), float(row[3])) == (0.5 * k, -0.25 * k)


def test_other_domain_sees_nothing(processes, ros_env):
    other = dict(ros_env, ROS_DOMAIN_ID=str(int(ros_env["ROS_DOMAIN_ID"]) + 1))
    listener = SUBSCRIBER.replace("time.monotonic() + 20", "time.monotonic() + 3")
    sub = processes.start([sys.executable, "-c", listener, "graph"], other)
    pub = processes.start([sys.executable, "-c", PUBLISHER.replace("+ 20", "+ 3")], ros_env)
    # (the publisher hears no subscriber in its domain: it gives up after 3 s, sending nothing)
    out, _ = sub.communicate(timeout=30)
    pub.wait(timeout=30)
    assert sub.returncode == 0, out
    assert not [line for line in out.splitlines() if line and line[0].isdigit()], out
