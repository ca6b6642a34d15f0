"""The rclpy-aware part of the workcell library.

- ``qos``: the QoS profiles of the ROS contract (sensor data, latched, reliable).
- ``conversions``: ROS messages <-> typed records (images, camera info, poses, detections,
  latents, markers, TF). Imports message types only, no node machinery.
- ``diagnostics``: frame/latency/rejection counters (rclpy-free) and a thin node helper
  that publishes them on /diagnostics at 1 Hz.
- ``tf_buffer``: a small TF buffer (tf2_ros is not in the wheels) fed from /tf and /tf_static;
  ``lookup(target, source, stamp_ns)`` composes the frame tree.

Node files (``*/node.py``) use these to stay thin: translate messages, call a core object.
"""
