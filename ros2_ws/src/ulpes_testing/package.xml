<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ulpes_testing</name>
  <version>0.1.0</version>
  <description>A pytest plugin for headless integration tests of a user's control law or controller node on the ULPES-Sim graph: fixtures that run the graph to its end (ulpes_run) or keep it live for an active test (ulpes_graph), a reserved ROS domain (ulpes_domain), readable assertions and golden-run regression.</description>
  <maintainer email="dev@ulpes-sim.invalid">ULPES-Sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ulpes_bringup</exec_depend>
  <exec_depend>ulpes_common</exec_depend>
  <exec_depend>ulpes_record</exec_depend>
  <exec_depend>python3-pytest</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
