<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on this machine only: interface lo, no multicast, discovery by unicast to
     127.0.0.1. Used by the tests, `crowdnav robot-sim --ros2` and `crowdnav demo --ros2`
     (CYCLONEDDS_URI=file://.../planners/ros2/loopback.xml); nothing leaves the machine. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
