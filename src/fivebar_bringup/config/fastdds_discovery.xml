<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile that fivebar run, the launch file and the tests give every process unless
     FASTRTPS_DEFAULT_PROFILES_FILE names another: a new participant announces itself 30 times,
     100 ms apart (the default: 5 times), so that one whose first announcements find the others
     not yet listening (processes still starting, 2 loaded cores) is discovered within those
     3 s instead of at the next periodic announcement, 3 s later. Measured on case D: without
     it the drives' first period came up to 1.7 s after their activation (they wait for the
     run's observer) and the run took 7.9-8.5 s; with it 0-0.2 s after, the run 6.4-7.5 s. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fivebar_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
