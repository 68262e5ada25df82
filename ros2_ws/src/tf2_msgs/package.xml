<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>The standard tf2_msgs interfaces (TFMessage, TF2Error, FrameGraph, LookupTransform) of ROS 2 Jazzy, declared with the same names and definitions because the ROS 2 wheels do not ship them.</description>
  <maintainer email="dev@ulpes-sim.invalid">ULPES-Sim developers</maintainer>
  <license>BSD</license>
  <url type="website">https://github.com/ros2/geometry2/tree/jazzy/tf2_msgs</url>
  <author>Eitan Marder-Eppstein (original tf2_msgs)</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
