# Parameters of the sim_bridge node (sim_bridge/runner.py BridgeConfig; `ros2 param describe`
# gives each one's description). Standard ROS 2 parameter file.
/**/sim_bridge:
  ros__parameters:
    rate_hz: 15.0              # camera frames per simulated second
    joint_rate_hz: 30.0
    resolution: "640x480"      # 640x480 | 424x240 | 320x240 | any WxH
    camera_model: d435         # d435 | d415 intrinsics
    camera_mount: stand        # stand | hand
    camera_eye: [0.85, 0.0, 0.65]
    camera_target: [0.0, 0.0, 0.0]
    noise: true
    seed: 0
    scene_seed: 0
    object_count: 3            # 0 = random 2-4
    object_set: train          # train | heldout
    real_time_factor: 1.0      # 0 = as fast as possible
    renderer: auto             # auto | egl | tiny
    publish_ground_truth: true
    ground_truth_on_demand: true  # mask pass + ground truth only while /sim/ground_truth/* has a subscriber
    ground_truth_every: 1      # segmentation + ground truth on every n-th frame
    render_scale: 1.0          # render smaller and upsample (nearest): faster, less detail
    robot_meshes: decimated    # decimated (visual meshes at 20 %, same colours) | visual (115k triangles) | collision (coarse, fastest)
    egl_shadow_map: false      # true = the EGL plugin's shadow map (cast shadows, ~2x CPU per frame)
    render_threads: 0          # llvmpipe threads (LP_NUM_THREADS); -1 = Mesa default (one per CPU)
    home_after_pick_place: true  # the arm returns home (out of the camera view) after each pick-and-place
