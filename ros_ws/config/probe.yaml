# Parameters of the probe nodes (workcell/tools/probe_nodes.py).
# Standard ROS 2 parameter file: keys are node names, `/**` matches every node.
/**:
  ros__parameters:
    image_topic: /probe/image
    detections_topic: /probe/detections
    width: 640
    height: 480
    n_objects: 3
    qos: sensor          # best effort, keep last 5, as the camera topics

/**/probe_talker:
  ros__parameters:
    rate_hz: 10.0
    count: 0             # 0 = publish until shut down

/**/probe_listener:
  ros__parameters:
    expect_count: 5
