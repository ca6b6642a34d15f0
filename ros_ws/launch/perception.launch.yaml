# DreamUp3D perception: RGB-D frames in, object masks, minimum-volume boxes in `world`, latents out.
#   workcell launch ros_ws/launch/perception.launch.yaml mode:=obpose
#   ros2 launch dreamup3d_perception perception.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
# Parameters come from $(dirname)/../config/dreamup3d.yaml
# (ros_ws/config in the checkout, share/dreamup3d_perception/config when installed); the args below override them.
launch:
- arg:
    name: checkpoint
    default: ""
    description: "DreamUp3D checkpoint (model.pt or its directory); empty = the shipped model (share/dreamup3d_perception/models/dreamup3d_cpu)"
- arg:
    name: mode
    default: "dreamup3d"
    description: "dreamup3d (shape completion) or obpose (boxes from observed points only)"
- arg:
    name: threads
    default: "1"
    description: "torch threads for inference"
- arg:
    name: autostart
    default: "true"
    description: "configure and activate at start; false: the node waits unconfigured for `workcell lifecycle set <node> configure`"
- node:
    pkg: dreamup3d_perception
    exec: dreamup3d_perception
    name: dreamup3d_perception
    output: screen
    param:
    - from: "$(dirname)/../config/dreamup3d.yaml"
    - name: checkpoint
      value: "$(var checkpoint)"
    - name: mode
      value: "$(var mode)"
    - name: threads
      value: "$(var threads)"
    - name: autostart
      value: "$(var autostart)"
