<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant defaults for the processes of this project (load it with
  FASTRTPS_DEFAULT_PROFILES_FILE=<this file>). A running participant answers a newly started one
  only at its next periodic announcement: every 3 s by default, so a fresh `ros2` command (or any
  new node) sees each running process somewhere within 3 s. Announcing every 0.5 s brings that
  under 0.5 s for a few hundred bytes per second on localhost. A participant that stops announcing
  (its process killed) leaves the graph after the 3 s lease, not the default 20 s, so that the
  executive and the supervisor see a dead node within seconds. Only timing changes: the wire
  protocol is standard RTPS, so a ROS 2 installation without this file still talks to the nodes.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="wipe_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
