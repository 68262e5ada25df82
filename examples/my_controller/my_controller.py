#!/usr/bin/env python3
"""My controller: the exoskeleton follows the patient's arm, a PD on the joint-angle difference,

    τ_m = kp (θ_p − θ_e) − kd θ̇_e      (per joint, N·m)

answering every exoskeleton state with a command carrying the same header stamp (lock-step: the
plant steps when the command of its current state is in). Written as the rclpy tutorials write
a node, with their default QoS (``create_publisher(T, topic, 10)``); of ULPES-Sim it uses only
the topic names and the message type ``ulpes_msgs/JointTorqueCommand``.

    python3 my_controller.py [--ros-args -p kp:=40.0 -p kd:=4.0]
"""
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ulpes_msgs.msg import JointTorqueCommand


def stamp_key(msg) -> int:
    """The lock-step key: the state's stamp in integer nanoseconds (exact)."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class MyController(Node):
    def __init__(self, **kwargs):
        super().__init__("my_controller", **kwargs)
        self.kp = self.declare_parameter("kp", 40.0).value
        self.kd = self.declare_parameter("kd", 4.0).value
        self.exo, self.patient = {}, {}  # stamp -> state, until both of a step are in
        # Readers before the writer: the plant starts stepping once it sees a publisher of the
        # torque command, and by then it must see our readers too (or step 0 could pass us by).
        self.create_subscription(JointState, "/ulpes/exo/joint_states", self.on_exo, 10)
        self.create_subscription(JointState, "/ulpes/patient/joint_states", self.on_patient, 10)
        self.pub = self.create_publisher(JointTorqueCommand, "/ulpes/exo/torque_command", 10)

    def on_exo(self, msg: JointState) -> None:
        self.exo[stamp_key(msg)] = msg
        self.answer(stamp_key(msg))

    def on_patient(self, msg: JointState) -> None:
        self.patient[stamp_key(msg)] = msg
        self.answer(stamp_key(msg))

    def answer(self, key: int) -> None:
        """Once both states of a step are in: the command for that step, same stamp."""
        if key not in self.exo or key not in self.patient:
            return
        exo, patient = self.exo.pop(key), self.patient.pop(key)
        cmd = JointTorqueCommand()
        cmd.header.stamp = exo.header.stamp
        cmd.effort = [self.kp * (patient.position[j] - exo.position[j])
                      - self.kd * exo.velocity[j] for j in range(2)]
        self.pub.publish(cmd)


def main() -> None:
    rclpy.init()
    node = MyController()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # stopped: SIGINT or SIGTERM
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
