<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ulpes_bench</name>
  <version>0.1.0</version>
  <description>ULPES-Sim's benchmarks (scripts/bench.py, one subcommand each): the graph against the middleware-free direct loop and the per-step budget, the plant step, the controllers, the per-step messages as CDR bytes, the model compiled with Cython, the visual topics and the live view, the recorder, reading a bag, run_sim around its graph, the studies serial against Ray; the date, commit and load average of every figure, and the README's tables of figures made from their JSON. Benchmarks print figures; they are never tests.</description>
  <maintainer email="dev@ulpes-sim.invalid">ULPES-Sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ulpes_bringup</exec_depend>
  <exec_depend>ulpes_common</exec_depend>
  <exec_depend>ulpes_sim</exec_depend>
  <exec_depend>ulpes_control</exec_depend>
  <exec_depend>ulpes_record</exec_depend>
  <exec_depend>ulpes_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the anchors bench.py bag reads the bag with; missing ones are installed into a side folder -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- bench.py live's headless Foxglove client -->
  <exec_depend>python3-websockets</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
