"""The rclpy-aware part of the workcell library.

- ``qos``: the QoS profiles of the ROS contract (sensor data, latched, reliable).
- ``conversions``: ROS messages <-> typed records (images, camera info, poses, detections,
  latents, markers, TF). Imports message types only, no node machinery.
- ``diagnostics``: frame/latency/rejection counters (rclpy-free) and a thin node helper
  that publishes them on /diagnostics at 1 Hz.
- ``params``: ``declare_config(node, CfgClass, descriptions)``: a @dataclass config as typed,
  described, read-only ROS parameters (int accepted for float; one-line ConfigError otherwise).
- ``sync``: pair colour / depth / camera_info by stamp (message_filters is not in the wheels).
- ``runner``: ``spin_node``, the ``main()`` of every node (clean Ctrl-C/SIGTERM, one-line errors).
- ``latest_frame``: ``LatestFrameWorker``, the perception nodes' worker thread: the model runs on the newest
  frame only; frames replaced while it is busy are counted as drops, bad frames as rejections.
- ``managed``: ``ManagedPerceptionNode``, the lifecycle skeleton of the perception nodes (configure/activate/
  deactivate/cleanup hooks, autostart, /diagnostics in every state) and the input faults they report.
- ``faults``: rclpy-free logic of those reports: stale input, time jumps of stamps and clock, the QoS advice.
- ``bench_transport``: ``workcell bench transport`` (640x480 RGB-D latency, SHM vs defaults).
- ``tf_buffer``: a small TF buffer (tf2_ros is not in the wheels) fed from /tf and /tf_static;
  ``lookup(target, source, stamp_ns)`` composes the frame tree.

Node files (``*/node.py``) use these to stay thin: translate messages, call a core object.
"""
