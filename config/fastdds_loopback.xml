<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy) profile that keeps all DDS traffic of cdpr_ros on this host:
  discovery and data over UDPv4 bound to 127.0.0.1 only, plus shared memory; the builtin
  transports (UDPv4 on every interface) are off. Used by the tests (tests/conftest.py) and
  `make demo` through FASTRTPS_DEFAULT_PROFILES_FILE (Fast DDS 2.x; FASTDDS_DEFAULT_PROFILES_FILE
  is its 3.x name and is set too). To reach a robot on a network, see README "Network".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cdpr_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cdpr_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cdpr_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cdpr_loopback_udp</transport_id>
        <transport_id>cdpr_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <!-- Discovery announcements: 20 at 0.1 s on start, then every 0.5 s (Fast DDS: 5 at
           0.1 s, then every 3 s). On loopback they cost nothing, and a node that starts just
           after another no longer waits up to 3 s to be seen. With the defaults, 2 of 3 demo
           runs had pid_controller miss the trajectory_publisher for 0.8 to 3 s; 0 of 3 with
           these (cdpr-demo, 40 s, this 2-core machine). -->
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
