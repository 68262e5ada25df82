<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of every ULPES-Sim process (the bootstrap points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless you set it yourself). ROS QoS (reliability, durability, history) still comes from
  the nodes; this file only sets what ROS 2 has no QoS for. tests/test_fastdds_profile.py checks
  what it is for.

  heartbeatPeriod 50 ms instead of Fast DDS's 3 s: a reliable writer learns which samples a
  reader lacks (and resends them) only when it heartbeats. On a loaded machine the shared-memory
  transport drops samples a slow reader cannot take in time; with 3 s heartbeats a 2 s run ended
  before the repair, and the per-node bag lost half of /tf (issue 17). It also bounds how long a
  writer waits for its readers' acknowledgements at the end of a run (wait_for_all_acked):
  measured 2.1-2.7 s with the default, 0.056 s with this.

  The other two settings take Fast DDS's event thread off the per-message path (issue 18):
  - nackSupressionDuration 20 ms instead of 0: after each send to a reader, a writer starts a
    timer that ends the sample's "under way" state; with 0 the event thread woke and took the
    writer's lock once per sample and reader (6 000 wake-ups a second in the per-node plant).
    A NACK that arrives within 20 ms of the send is ignored; the next 50 ms heartbeat asks again.
  - disable_heartbeat_piggyback: once a keep-last history is full (after 1 000 steps) Fast DDS
    adds a heartbeat to every sample, and every reader answers each with a timer and an
    ACKNACK. The periodic 50 ms heartbeat is what repairs and acknowledgements need.
  Measured (per-node, recorded, 10 s, alternated with the previous profile): the event threads'
  CPU 1.22 s -> 0.25 s per 6 s of run; see the README's Performance section.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ulpes_default_writer" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      <nackSupressionDuration><sec>0</sec><nanosec>20000000</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
