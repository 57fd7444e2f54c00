<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile that fivebar run, the launch file and the tests give every process unless
     FASTRTPS_DEFAULT_PROFILES_FILE names another.
     - A new participant announces itself 30 times, 100 ms apart (the default: 5 times), so that
       one whose first announcements find the others not yet listening (processes still
       starting, 2 loaded cores) is discovered within those 3 s instead of at the next periodic
       announcement. Measured on case D: without it the drives' first period came up to 1.7 s
       after their activation (they wait for the run's observer) and the run took 7.9-8.5 s;
       with it 0-0.2 s after, the run 6.4-7.5 s.
     - Every participant then announces itself every 250 ms (the default: 3 s). A participant
       past its first announcements is found by a new one only at its next periodic one: a
       writer of a new process reached a reader of a 2 s old one 2.3-3.3 s after its first
       publication in 3 of 12 trials on a quiet host (8 of 25 under load), the latched plan
       reaching the live view after the motion had ended; with 250 ms, at most 0.6 s in 16
       quiet trials and 0.44 s in 25 loaded ones (none over 1 s); bench/bench_discovery.py.
       Cost: 0.2 % of a core per participant. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fivebar_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
