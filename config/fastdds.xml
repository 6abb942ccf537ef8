<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of every process of the graph (nodes/dds_profile.py sets it unless a profile
     file is given). Each participant announces itself every 250 ms instead of Fast DDS's 3 s, and
     is dropped 5 s after its last announcement instead of 20 s.
     - A new participant learned of the ones already running from their periodic announcement
       when the first exchange was missed: the node list of a process that joined a running graph
       was complete after 0.1 s or after 1.6-3.4 s (18 of 40 joins), idle or beside a CPU hog;
       with this profile after at most 0.71 s (34 joins). The learner's and `weightlift graph`'s
       checks for another graph in the domain rest on that list.
     - A SIGKILLed process's nodes leave the node list after 5.0 s (measured), not 20 s: a driver
       restarted after an e-stop is used that much sooner.
     config/fastdds_adapter.xml repeats the participant section (test/test_dds_profile.py). -->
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
</profiles>
