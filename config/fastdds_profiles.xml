<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profiles for every process of a trial. stack.yaml points FASTRTPS_DEFAULT_PROFILES_FILE
  here and sets ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that rmw_fastrtps keeps these
  transports (with LOCALHOST it installs its own UDP + shared-memory pair and ignores both this
  file's transports and FASTDDS_BUILTIN_TRANSPORTS: checked with rclpy 7.1.6, Fast DDS 2.14).
  rmw_fastrtps still maps each publisher's ROS QoS onto the writer profile.

  Participant: UDP on 127.0.0.1 only, discovery by unicast to the local ports of participant ids
  0..31 (what LOCALHOST discovery does, so nodes started by hand with
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, e.g. `topic echo`, still find the trial and talk to it
  over UDP). No shared memory: a killed node leaves no /dev/shm segment, and no process waits on
  a lock or buffer in a segment shared with a slower one (with shared memory, 335 ms stalls of
  every node at once were seen while low-priority processes lagged).

  Writers: a HEARTBEAT every 100 ms instead of Fast DDS's 3 s. Readers acknowledge in reply, so a
  200 Hz writer held ~600 unacknowledged samples per reader that one ACKNACK then released at
  once: measured with `perf sched` on the 2-core machine, the plant's receive thread ran ~2 ms
  every 3.000 s on the tick path's CPU and those ticks missed their deadline (with a 10-deep
  writer history publish() even blocked until then). 100 ms (our choice): ~20 samples per
  acknowledgement, the periodic bursts are gone, for ~10 heartbeats/s per writer and reader.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>headneck_udp_localhost</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="headneck_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>headneck_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <avoid_builtin_multicast>true</avoid_builtin_multicast>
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
    <data_writer profile_name="headneck_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
