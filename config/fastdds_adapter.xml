<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of driver_adapter's process only (nodes/driver_adapter.py, main): every
     process's participant profile (config/fastdds.xml, repeated here: one profile file a process)
     and reliable writers that ask their readers to acknowledge (a heartbeat) every 10 ms while
     data is unacknowledged, instead of Fast DDS's 3 s. A reset waits until every reader has
     acknowledged its homing commands; the last of them were otherwise acknowledged only at that
     periodic heartbeat (2.0-2.7 s a reset, measured). Acknowledged data sends no heartbeat:
     nothing more on the wire between resets. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="weightlift_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration>
            <sec>5</sec>
            <nanosec>0</nanosec>
          </leaseDuration>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="driver_adapter_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
