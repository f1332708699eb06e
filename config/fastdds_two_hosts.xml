<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS participant profile for a node talking to one other host (scripts/multihost_demo.sh
     fills in @PEER_ADDRESS@ per host and selects the profile with FASTRTPS_DEFAULT_PROFILES_FILE and
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, so that the RMW leaves this configuration alone).

     * Transports: UDPv4 only. No shared-memory transport: processes in different network namespaces
       of one machine still share /dev/shm, and Fast DDS would carry their data through it instead
       of the network.
     * Discovery: no multicast (a unicast metatraffic locator replaces the default multicast one);
       the initial peers are this host's loopback and the peer's address, each probed on the ports
       of the first maxInitialPeersRange participants of the domain.
     * Socket buffers of 4 MiB (the kernel caps them at net.core.[rw]mem_max): the 4 kHz streams go
       through UDP on the host's loopback too, and a subscriber that falls behind for a moment (the
       recorder) must not lose samples in a full socket buffer. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>udpv4_only</transport_id>
            <type>UDPv4</type>
            <maxInitialPeersRange>32</maxInitialPeersRange>
            <sendBufferSize>4194304</sendBufferSize>
            <receiveBufferSize>4194304</receiveBufferSize>
        </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="two_hosts" is_default_profile="true">
        <rtps>
            <builtin>
                <metatrafficUnicastLocatorList>
                    <locator>
                        <udpv4/>
                    </locator>
                </metatrafficUnicastLocatorList>
                <initialPeersList>
                    <locator>
                        <udpv4>
                            <address>127.0.0.1</address>
                        </udpv4>
                    </locator>
                    <locator>
                        <udpv4>
                            <address>@PEER_ADDRESS@</address>
                        </udpv4>
                    </locator>
                </initialPeersList>
            </builtin>
            <userTransports>
                <transport_id>udpv4_only</transport_id>
            </userTransports>
            <useBuiltinTransports>false</useBuiltinTransports>
        </rtps>
    </participant>
</profiles>
