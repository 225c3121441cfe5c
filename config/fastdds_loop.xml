<?xml version="1.0" encoding="UTF-8" ?>
<!--
  flma_ros: Fast DDS (2.14, as rmw_fastrtps_cpp of ROS 2 Jazzy ships it) timing for a
  closed loop over a network that loses packets.

  Use on every machine of the loop (writers send heartbeats, readers answer them):
    export FASTRTPS_DEFAULT_PROFILES_FILE=<share/flma_ros>/config/fastdds_loop.xml

  A reliable reader learns that a sample was lost only from a later heartbeat of its
  writer (heartbeats are not piggybacked on each sample). The loop sends one state
  and waits for its command (lockstep), so no later sample reveals the loss: with
  Fast DDS's defaults (heartbeat every 3 s, 5 ms before a reader answers a heartbeat,
  5 ms before a writer answers a NACK) every lost datagram stalls the loop for about
  3 s. Here:

  - heartbeatPeriod 1 ms (default 3 s): one control period at the default 1 kHz rate,
    so a lost sample is noticed within a period of its sending. A writer sends
    periodic heartbeats only while some reader has not acknowledged a sample: idle
    writers (parameters, rosout) send none.
  - heartbeatResponseDelay 0 (default 5 ms): readers answer at once (ACKNACK).
  - nackResponseDelay 0 (default 5 ms): writers resend a NACKed sample at once.

  The delays exist to merge the answers of many readers of one multicast writer; the
  loop's topics have one to three unicast readers each. These are default profiles:
  they apply to every DataWriter and DataReader of the process. rmw_fastrtps takes
  them as the base and sets the ROS QoS (history, depth, reliability, durability)
  from the node's code on top, so RMW_FASTRTPS_USE_QOS_FROM_XML is not needed.
  Measured in README.md, "Across hosts".
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="flma_loop_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>1000000</nanosec>
        </heartbeatPeriod>
        <nackResponseDelay>
          <sec>0</sec>
          <nanosec>0</nanosec>
        </nackResponseDelay>
      </times>
    </data_writer>
    <data_reader profile_name="flma_loop_reader" is_default_profile="true">
      <times>
        <heartbeatResponseDelay>
          <sec>0</sec>
          <nanosec>0</nanosec>
        </heartbeatResponseDelay>
      </times>
    </data_reader>
  </profiles>
</dds>
