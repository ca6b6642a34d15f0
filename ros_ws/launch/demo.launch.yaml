# The closed-loop rearrangement demo's processes: simulated workcell, the planner (with its
# perception in-process), optionally the DreamUp3D perception node and a recorder.
# `workcell demo` starts this file and drives it (reset scene, set goal, shuffle, rearrange).
#   workcell launch ros_ws/launch/demo.launch.yaml perception:=geometric record:=true output:=bags/demo
#   ros2 launch rearrange_planner demo.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
launch:
- arg:
    name: perception
    default: "dreamup3d"
    description: "the planner's perception: dreamup3d | geometric | oracle"
- arg:
    name: checkpoint
    default: ""
    description: "checkpoint of the learned perception (empty: the shipped one)"
- arg:
    name: perception_node
    default: "false"
    description: "also run the dreamup3d_perception node (publishes /perception/* for viewers and the bag)"
- arg:
    name: record
    default: "true"
    description: "record the session to a bag"
- arg:
    name: output
    default: ""
    description: "bag directory (empty: bags/session_<UTC time>)"
- arg:
    name: scene_seed
    default: "0"
    description: "seed of the scene the simulator builds at start"
- arg:
    name: real_time_factor
    default: "0.0"
    description: "simulated seconds per wall second (0 = as fast as possible)"
- arg:
    name: rate_hz
    default: "5.0"
    description: "camera frame rate (simulated time)"
- include:
    file: $(find-pkg-share sim_bridge)/launch/sim.launch.yaml
    arg:
    - name: scene_seed
      value: $(var scene_seed)
    - name: real_time_factor
      value: $(var real_time_factor)
    - name: rate_hz
      value: $(var rate_hz)
- node:
    pkg: rearrange_planner
    exec: rearrange_planner
    name: rearrange_planner
    output: screen
    param:
    - from: "$(dirname)/../config/rearrange_planner.yaml"
    - name: perception
      value: "$(var perception)"
    - name: checkpoint
      value: "$(var checkpoint)"
- include:
    file: $(find-pkg-share dreamup3d_perception)/launch/perception.launch.yaml
    if: $(var perception_node)
- include:
    file: $(find-pkg-share workcell)/launch/record.launch.yaml
    if: $(var record)
    arg:
    - name: output
      value: $(var output)
    - name: all
      value: "true"
    - name: zstd
      value: "true"
