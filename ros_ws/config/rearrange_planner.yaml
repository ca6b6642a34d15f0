# Parameters of the rearrange_planner node (rearrange_planner/node.py PARAMETERS; `ros2 param
# describe /rearrange_planner <name>` gives each one's description). Standard ROS 2 parameter file.
/**/rearrange_planner:
  ros__parameters:
    perception: dreamup3d          # a workcell.pipelines name (dreamup3d | geometric | obpose) or oracle
    checkpoint: ""                 # empty: the shipped checkpoint of the learned pipeline
    match_metric: cosine           # cosine | l2
    match_max_cost: 0.5            # reject matches with a larger latent distance
    match_ambiguity_margin: 0.05   # report a match ambiguous when a rival is this close
    position_tolerance_m: 0.02     # placed: within 2 cm of the goal (planar) ...
    yaw_tolerance_deg: 15.0        # ... and 15 degrees (symmetry-aware)
    check_yaw: true
    max_steps: 0                   # 0: 3 x goal objects + 2 pick-and-place attempts
    max_retries: 2                 # failed attempts per object before giving up on it
    pick_place_action: /sim_bridge/pick_place   # any workcell_msgs/PickPlace server
    pick_place_timeout_s: 180.0
    frame_timeout_s: 15.0
