<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS discovery for runs on one machine (campaigns, tests, the demo). Fast DDS's
     default announces a participant every 3 s after its initial burst; a participant whose
     first announcements were missed is then found up to 3 s late, and whatever its
     publishers sent before is lost to a subscriber that was already running. Announcing every
     250 ms bounds that to a quarter of a second (measured: the recorder's gate opened 2.5-3.3 s
     after the sim started in 24 of 38 runs with the default, within 0.45 s in 8 of 8 with
     this profile). Used when FASTRTPS_DEFAULT_PROFILES_FILE is not set
     (auv_tools.launching.node_environment). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="auv_localhost_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>10</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
