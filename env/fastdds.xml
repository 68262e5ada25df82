<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of every ULPES-Sim process (the bootstrap points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless you set it yourself). ROS QoS (reliability, durability, history) still comes from
  the nodes; this file only sets what ROS 2 has no QoS for.

  heartbeatPeriod 50 ms instead of Fast DDS's 3 s: a reliable writer learns which samples a
  reader lacks (and resends them) only when it heartbeats. On a loaded machine the shared-memory
  transport drops samples a slow reader cannot take in time; with 3 s heartbeats a 2 s run ended
  before the repair, and the per-node bag lost half of /tf (issue 17). It also bounds how long a
  writer waits for its readers' acknowledgements at the end of a run (wait_for_all_acked):
  measured 2.1-2.7 s with the default, 0.056 s with this.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ulpes_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
