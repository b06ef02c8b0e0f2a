<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy) profile for a graph split over two hosts, e.g. the robot
  (sim_node or the hardware driver) on one and the controllers on the other (README "Network").
  Use the same file on both hosts, each with its own two environment variables (Fast DDS
  expands ${NAME} when it loads the file; an unset one makes the profile fail to load):

    CDPR_DDS_ADDRESS  this host's IPv4 address on the robot network, e.g. 10.231.0.1
    CDPR_DDS_PEER     the other host's IPv4 address on it,            e.g. 10.231.0.2

  and FASTRTPS_DEFAULT_PROFILES_FILE (FASTDDS_DEFAULT_PROFILES_FILE in Fast DDS 3.x) naming
  this file, ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (the profile alone decides) and the
  same ROS_DOMAIN_ID on both hosts.

  - Only UDPv4 on CDPR_DDS_ADDRESS (interfaceWhiteList); the builtin transports (UDP on every
    interface, shared memory) are off. Nodes on the same host talk over that address too.
  - Discovery is unicast only: no multicast locator; each participant announces itself to the
    well-known discovery ports of both addresses (participant ids 0..15, maxInitialPeersRange),
    so up to 16 nodes per host find each other with no multicast on the network.
  tests/test_two_hosts.py runs a graph on two network namespaces with this profile.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cdpr_two_hosts_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>16</maxInitialPeersRange>
      <interfaceWhiteList>
        <address>${CDPR_DDS_ADDRESS}</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cdpr_two_hosts" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- announcements: 20 at 0.1 s on start, then every 0.5 s (Fast DDS: 5, then every
             3 s), so a node started just after another is found within a second, as in
             config/fastdds_loopback.xml (a controller that has not found the trajectory
             publisher yet holds still when a trajectory starts) -->
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4>
              <address>${CDPR_DDS_ADDRESS}</address>
            </udpv4>
          </locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>${CDPR_DDS_ADDRESS}</address>
            </udpv4>
          </locator>
          <locator>
            <udpv4>
              <address>${CDPR_DDS_PEER}</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>cdpr_two_hosts_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
