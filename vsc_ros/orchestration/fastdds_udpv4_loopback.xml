<?xml version="1.0" encoding="UTF-8"?>
<!-- shipped with vsc_ros (vsc_ros/orchestration/plan.py, transport_environment): a realtime run of separate
     processes, or one that must outlive a node's death, keeps Fast DDS off shared memory; UDPv4 on 127.0.0.1
     only keeps its graph on this host -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>vsc_ros_udpv4_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="vsc_ros_udpv4_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>vsc_ros_udpv4_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <!-- a restarted node finds the graph within a period of this (Fast DDS's default 3 s) -->
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="vsc_ros_writer" is_default_profile="true">
      <!-- a new reader gets a reliable writer's samples from its first heartbeat on (default each 3 s) -->
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
