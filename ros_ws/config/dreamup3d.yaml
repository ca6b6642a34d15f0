# Parameters of the dreamup3d_perception node (dreamup3d_perception/node.py; `ros2 param describe`
# gives each one's description). Standard ROS 2 parameter file.
/**/dreamup3d_perception:
  ros__parameters:
    checkpoint: ""                     # empty = the shipped model (share/dreamup3d_perception/models/dreamup3d_cpu)
    mode: dreamup3d                    # dreamup3d (shape completion before the box search) | obpose
    n_points: 0                        # points fed to the network; 0 = the checkpoint's N
    k_slots: 0                         # IC-SBP object slots; 0 = the checkpoint's K
    world_frame: world                 # frame of the output boxes and object_<id> TF frames
    camera_frame: ""                   # empty = the colour image's header.frame_id
    color_topic: /camera/camera/color/image_raw
    depth_topic: /camera/camera/aligned_depth_to_color/image_raw
    camera_info_topic: /camera/camera/aligned_depth_to_color/camera_info
    namespace: /perception
    input_reliable: false              # false = sensor-data QoS (best effort), as the contract says
    publish_tf: true
    threads: 1                         # torch threads for inference
    tf_timeout_s: 0.5                  # largest stamp gap of a usable world <- camera transform
    self_filter: true                  # leave the robot's points out (checkpoints with preprocess.robot_margin_m > 0)
    joint_state_topic: /joint_states
    joint_state_tolerance_s: 0.1       # largest stamp gap of a frame's joint state
    autostart: true                    # configure + activate at start (false: a managed start, `workcell lifecycle set`)
    stale_after_s: 1.0                 # no RGB-D pair for this long = "stale input" (WARN on /diagnostics)
    time_jump_back_s: 0.0              # a frame stamp further back than this resets the object ids (a looped bag)
