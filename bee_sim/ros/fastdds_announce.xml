<?xml version="1.0" encoding="UTF-8" ?>
<!-- bee_sim's default Fast DDS participant profile (bee_sim.ros.discovery.fast_dds_defaults):
     the participant announces itself 10 times 0.2 s apart when it starts, and then every 1 s
     (Fast DDS's defaults: 5 times 0.1 s apart, then every 3 s). A run's processes start over
     2-3 s, and a participant missed by the first announcements was found only at its next one,
     3 s later: 10 agents were ready 5.5-7.6 s after the world began waiting, 4.3-4.8 s with
     this profile (docs/ros.md, "Announcements"). Everything else is Fast DDS's default. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="bee_sim_announce" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>20</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>200000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
