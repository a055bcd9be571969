<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS profile of the embedded default: every service on one machine, loopback only,
     no multicast. Use with CYCLONEDDS_URI=file://$PWD/deploy/cyclonedds/loopback.xml -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo" />
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1" />
      </Peers>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="8MB" />
    </Internal>
  </Domain>
</CycloneDDS>
