"""ulpes_record: the recorder node (rclpy) and ROS-free bag tools (writer, reader, metrics, plots).
"""
__version__ = "0.1.0"
