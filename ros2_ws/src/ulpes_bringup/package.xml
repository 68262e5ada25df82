<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ulpes_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the ULPES-Sim graph: scenario files and their effective parameters, starting and stopping the node processes, and the run_sim front end (progress, summary).</description>
  <maintainer email="dev@ulpes-sim.invalid">ULPES-Sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ulpes_common</exec_depend>
  <exec_depend>ulpes_sim</exec_depend>
  <exec_depend>ulpes_control</exec_depend>
  <exec_depend>ulpes_record</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>domain_coordinator</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>ulpes_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-pytest</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
