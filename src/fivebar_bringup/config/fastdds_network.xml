<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for a suite spread over hosts (the drives on one, planner and dynamics on
     another): reliable writers announce their state every 20 ms instead of the default 3 s, so a
     lost datagram is repaired within a few tens of ms instead of stalling the command stream.
     Use: FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_network.xml on every host. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="fivebar_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="fivebar_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
