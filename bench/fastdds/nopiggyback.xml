<?xml version="1.0" encoding="UTF-8" ?>
<!-- bench/bench_floor.py variant "nopiggyback": reliable writers send no heartbeat piggybacked on
     their data (only the periodic one). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="floor_writer" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
  </data_writer>
</profiles>
