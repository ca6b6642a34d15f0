# The whole stack on one machine: simulated workcell, perception, optionally the APEX
# tracker and a recorder. Each part is its component's own launch file, included from its package (ament index).
#   workcell launch ros_ws/launch/workcell.launch.yaml
#   workcell launch ros_ws/launch/workcell.launch.yaml apex:=true record:=true scene_seed:=4
#   workcell launch ros_ws/launch/workcell.launch.yaml sim:=false     (a real camera drives it)
#   ros2 launch workcell workcell.launch.yaml                  (installed with colcon, on a ROS 2 Jazzy machine)
# Launch arguments given on the command line also reach the included files (as in
# `ros2 launch`), e.g. resolution:=424x240 for sim, mode:=obpose for perception.
launch:
- arg:
    name: sim
    default: "true"
    description: "start the simulated workcell (sim_bridge: camera, robot, ground truth)"
- arg:
    name: perception
    default: "true"
    description: "start DreamUp3D / ObPose perception (/perception/*)"
- arg:
    name: apex
    default: "false"
    description: "start the APEX tracker (/apex/*)"
- arg:
    name: record
    default: "false"
    description: "record every topic to a bag (bags/session_<UTC time> unless output:= is given)"
- arg:
    name: scene_seed
    default: "0"
    description: "seed of the simulated scene"
- include:
    file: $(find-pkg-share sim_bridge)/launch/sim.launch.yaml
    if: $(var sim)
    arg:
    - name: scene_seed
      value: $(var scene_seed)
- include:
    file: $(find-pkg-share dreamup3d_perception)/launch/perception.launch.yaml
    if: $(var perception)
- include:
    file: $(find-pkg-share apex_tracker)/launch/apex.launch.yaml
    if: $(var apex)
- include:
    file: $(find-pkg-share workcell)/launch/record.launch.yaml
    if: $(var record)
    arg:
    - name: all
      value: "true"
