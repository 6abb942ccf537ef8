<?xml version="1.0" encoding="UTF-8" ?>
<!-- bench/bench_floor.py variant "noacks": readers send no positive acknowledgements (only NACKs
     for what they miss); a writer takes a sample as acknowledged after 1 s. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="floor_writer" is_default_profile="true">
    <qos>
      <disablePositiveAcks>
        <enabled>true</enabled>
        <duration><sec>1</sec></duration>
      </disablePositiveAcks>
    </qos>
  </data_writer>
  <data_reader profile_name="floor_reader" is_default_profile="true">
    <qos>
      <disablePositiveAcks>
        <enabled>true</enabled>
      </disablePositiveAcks>
    </qos>
  </data_reader>
</profiles>
