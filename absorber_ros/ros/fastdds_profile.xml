<?xml version="1.0" encoding="UTF-8"?>
<!-- absorber_ros's Fast DDS defaults (absorber_ros/ros/dds.py): reliable writers send their heartbeat every 50 ms
     instead of Fast DDS's 3 s, so that a reader that lost a sample asks for it again within one tick of the pace,
     and a node waiting for the tail of a run to be acknowledged (wait_for_all_acked) waits 50 ms, not up to 3 s.
     rmw_fastrtps applies the ROS QoS of each topic over this profile. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="absorber_ros_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
