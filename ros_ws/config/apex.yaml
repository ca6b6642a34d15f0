# Parameters of the apex_tracker node (apex_tracker/node.py; `ros2 param describe` gives each
# one's description). Standard ROS 2 parameter file.
/**/apex_tracker:
  ros__parameters:
    checkpoint: ""                                   # empty = the shipped model (share/apex_tracker/models/apex_cpu)
    color_topic: /camera/camera/color/image_raw
    camera_info_topic: /camera/camera/color/camera_info
    namespace: /apex
    threads: 1                                       # torch threads for inference
    time_jump_s: 1.0                                 # reset tracks on a stamp jump forward larger than this
    time_jump_back_s: 0.0                            # reset tracks on a stamp step back larger than this
    stale_after_s: 1.0                               # no image for this long = "stale input" (WARN on /diagnostics)
    autostart: true                                  # configure + activate at start (false: `workcell lifecycle set`)
