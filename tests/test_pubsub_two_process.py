"""Two processes exchange a ulpes_msgs type on a private ROS domain, localhost discovery only."""
import sys

import pytest

pytestmark = pytest.mark.integration

PUBLISHER = r"""
import time, rclpy
from ulpes_msgs.msg import JointTorqueCommand
rclpy.init()
node = rclpy.create_node("test_publisher")
from ulpes_common.topics import graph_qos
# Reliable + transient-local, as the graph uses: discovery finishing on the two sides at
# different moments must not lose the first message.
pub = node.create_publisher(JointTorqueCommand, "/ulpes/test/command", graph_qos(100))
deadline = time.monotonic() + 20
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
for k in range(20):
    msg = JointTorqueCommand()
    msg.header.stamp.sec, msg.header.stamp.nanosec = k, 1000 * k
    msg.effort = [0.5 * k, -0.25 * k]
    pub.publish(msg)
    time.sleep(0.01)
time.sleep(1.0)
rclpy.shutdown()
"""

SUBSCRIBER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile
from ulpes_msgs.msg import JointTorqueCommand
rclpy.init()
node = rclpy.create_node("test_subscriber")
got = []
from ulpes_common.topics import graph_qos, subscription_qos
qos = {"graph": graph_qos(100), "volatile": subscription_qos(100), "tutorial": 10}[sys.argv[1]]
node.create_subscription(JointTorqueCommand, "/ulpes/test/command", got.append, qos)
deadline = time.monotonic() + 20
while len(got) < 20 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
for m in got:
    print(m.header.stamp.sec, m.header.stamp.nanosec, m.effort[0], m.effort[1])
rclpy.shutdown()
"""


@pytest.mark.parametrize("sub_qos", ["graph", "volatile", "tutorial"])
def test_two_processes_exchange_joint_torque_command(processes, ros_env, sub_qos):
    """The graph's transient-local publisher reaches a transient-local, the graph's volatile and
    a tutorial (depth 10) subscriber alike, losing nothing: it publishes only once matched."""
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
    out, _ = sub.communicate(timeout=30)
    pub.wait(timeout=30)
    assert sub.returncode == 0, out
    assert not [line for line in out.splitlines() if line and line[0].isdigit()], out
