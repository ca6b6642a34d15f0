"""rosbag2 (MCAP storage) bags: write, read, recover, inspect, record, play and replay.

Pure core (no rclpy): ``writer`` (BagWriter), ``reader`` (BagReader), ``recover``,
``info``, ``msgdefs`` (message definition text for MCAP schemas), ``qos_yaml`` (QoS profile
serialisation as rosbag2 writes it), ``tf_tree``. ROS glue: ``recorder_node``,
``player_node``; ``replay`` uses rclpy's serialisation only (no DDS).
"""
