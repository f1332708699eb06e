<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS: UDPv4 only (no shared-memory transport), for nodes on different hosts or network
     namespaces. Processes in different network namespaces of one machine still share /dev/shm;
     without this profile Fast DDS could carry their data through shared memory instead of the
     network. Used by scripts/multihost_demo.sh (FASTRTPS_DEFAULT_PROFILES_FILE). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>udpv4_only</transport_id>
            <type>UDPv4</type>
        </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="udpv4_only_participant" is_default_profile="true">
        <rtps>
            <userTransports>
                <transport_id>udpv4_only</transport_id>
            </userTransports>
            <useBuiltinTransports>false</useBuiltinTransports>
        </rtps>
    </participant>
</profiles>
