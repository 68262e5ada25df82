<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ulpes_experiments</name>
  <version>0.1.0</version>
  <description>Studies on the ULPES-Sim graph: scenario variants, one runner of one graph (timeout, retry of an incomplete recording, reuse keyed on every parameter), outcome classification, study metrics, statistics, tables and figures; Ray as the engine (local instance or a cluster). The law comparison, sensitivity sweep, hand-over comparison, Case-3 Monte-Carlo, J_r and loop-delay studies, and the tuner of every law's gains (Optuna TPE, ask-and-tell).</description>
  <maintainer email="dev@ulpes-sim.invalid">ULPES-Sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ulpes_bringup</exec_depend>
  <exec_depend>ulpes_common</exec_depend>
  <exec_depend>ulpes_sim</exec_depend>
  <exec_depend>ulpes_control</exec_depend>
  <exec_depend>ulpes_record</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Ray core (pinned in env/requirements.lock.txt); rosdep has no system package for it -->
  <exec_depend>python3-ray-pip</exec_depend>
  <!-- Optuna (the tuner's TPE sampler; pinned in env/requirements.lock.txt); rosdep has no key -->
  <exec_depend>python3-optuna-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
