<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that keeps every DDS packet on this machine: shared memory for data between
  local processes, UDPv4 restricted to 127.0.0.1 for discovery and as fallback, no builtin
  transports (they would bind every interface and multicast), unicast-only metatraffic and
  initial peers on 127.0.0.1. User data locators are left to Fast DDS so that local
  processes use shared memory (an explicit UDP default unicast list would force UDP). A
  participant that stops announcing itself for 5 s (a node killed by kill -9) leaves the graph
  (the default lease is 20 s): the trainer notices a dead recorder within seconds. Loaded
  through FASTRTPS_DEFAULT_PROFILES_FILE (env.sh does it).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>uav_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>uav_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- initial peers are probed on the ports of participant ids 0..N-1: allow many local
             processes (sim, encoder, agent, recorder, tests) to find each other. -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="uav_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>uav_shm</transport_id>
          <transport_id>uav_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
