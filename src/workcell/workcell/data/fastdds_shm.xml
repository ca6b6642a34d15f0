<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile shipped with the workcell: shared-memory transport only, sized for
  640x480 (and 1280x720) RGB-D frames. With the default transports a 640x480 image is
  split into 64 KB UDP fragments through a 512 KB segment: hundreds of milliseconds of
  tail latency and lost frames. All our processes run on one machine (discovery range
  LOCALHOST), so shared memory carries everything. To talk to other machines, point
  FASTRTPS_DEFAULT_PROFILES_FILE at your own profile (or unset it and set
  FASTDDS_BUILTIN_TRANSPORTS).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>workcell_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="workcell_shm_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>workcell_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
