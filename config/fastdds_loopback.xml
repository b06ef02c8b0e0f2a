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
    </rtps>
  </participant>
</profiles>
