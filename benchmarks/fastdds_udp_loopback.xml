<?xml version="1.0" encoding="UTF-8" ?>
<!-- A Fast DDS participant profile for benchmarks/robot_faults.py (`--driver-transport
     loopback_udp`): UDP on the loopback interface only, no shared-memory transport. Under
     ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps always adds shared memory; the
     benchmark starts the driver alone with SYSTEM_DEFAULT and this file instead, so that its
     writes go out over UDP on 127.0.0.1 (still reachable from this host only) and it finds the
     LOCALHOST participants through their unicast peers there. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="loopback_udp_participant" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>loopback_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
