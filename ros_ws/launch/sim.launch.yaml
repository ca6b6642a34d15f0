# The simulated workcell: the sim_bridge node (pybullet Franka Panda + RealSense-like camera).
#   workcell launch ros_ws/launch/sim.launch.yaml scene_seed:=3 resolution:=424x240
#   ros2 launch sim_bridge sim.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
# Parameters come from $(dirname)/../config/sim_bridge.yaml
# (ros_ws/config in the checkout, share/sim_bridge/config when installed); the args below override them.
launch:
- arg:
    name: scene_seed
    default: "0"
    description: "seed of the scene built at start"
- arg:
    name: object_count
    default: "3"
    description: "objects in the scene at start (0 = random 2-4)"
- arg:
    name: resolution
    default: "640x480"
    description: "camera resolution (640x480, 424x240, 320x240 or WxH)"
- arg:
    name: rate_hz
    default: "15.0"
    description: "camera frame rate in Hz"
- arg:
    name: real_time_factor
    default: "1.0"
    description: "simulated seconds per wall second (0 = as fast as possible)"
- arg:
    name: noise
    default: "true"
    description: "apply the depth and colour noise model"
- arg:
    name: ground_truth_every
    default: "1"
    description: "segmentation and ground truth on every n-th frame only"
- arg:
    name: render_scale
    default: "1.0"
    description: "render at this fraction of the resolution and upsample (nearest)"
- arg:
    name: robot_meshes
    default: "decimated"
    description: "draw the Panda with its visual (detailed, 115k triangles), decimated (visual meshes simplified to 20%, the node default) or collision (coarse, fastest) meshes"
- arg:
    name: render_threads
    default: "0"
    description: "llvmpipe rasteriser threads (-1 = Mesa default, one per CPU; 0 = in the rendering thread)"
- arg:
    name: egl_shadow_map
    default: "false"
    description: "keep the EGL renderer's shadow map (cast shadows, about twice the CPU per frame)"
- arg:
    name: ground_truth_on_demand
    default: "true"
    description: "segmentation + ground truth only while /sim/ground_truth/* has a subscriber"
- arg:
    name: renderer
    default: "auto"
    description: "auto (EGL if it loads, else tiny), egl or tiny"
- node:
    pkg: sim_bridge
    exec: sim_bridge
    name: sim_bridge
    output: screen
    param:
    - from: "$(dirname)/../config/sim_bridge.yaml"
    - name: scene_seed
      value: "$(var scene_seed)"
    - name: object_count
      value: "$(var object_count)"
    - name: resolution
      value: "$(var resolution)"
    - name: rate_hz
      value: "$(var rate_hz)"
    - name: real_time_factor
      value: "$(var real_time_factor)"
    - name: noise
      value: "$(var noise)"
    - name: ground_truth_every
      value: "$(var ground_truth_every)"
    - name: renderer
      value: "$(var renderer)"
    - name: render_scale
      value: "$(var render_scale)"
    - name: robot_meshes
      value: "$(var robot_meshes)"
    - name: render_threads
      value: "$(var render_threads)"
    - name: ground_truth_on_demand
      value: "$(var ground_truth_on_demand)"
    - name: egl_shadow_map
      value: "$(var egl_shadow_map)"
