<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS for the tests (test/conftest.py points FASTRTPS_DEFAULT_PROFILES_FILE here, with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that rmw_fastrtps takes this profile as
     it is): what rmw_fastrtps's LOCALHOST range sets up, loopback UDP and discovery by
     unicast to 127.0.0.1, without the shared-memory transport it adds beside it. Why: under
     the suite's load Fast DDS's shared-memory port allocation races (eProsima/Fast-DDS#6117,
     #5737); a participant that loses it logs 'Failed init_port fastrtps_port<N>:
     open_and_lock_file failed', announces a port another process holds, hears nothing there
     and is never matched (docs/development.md, "Teardown"). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_localhost</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <!-- discovery sends to the first 32 participant ports of the domain on 127.0.0.1 -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="tests_udp_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_localhost</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <!-- a default unicast locator: no multicast discovery locator -->
        <metatrafficUnicastLocatorList>
          <locator/>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
