# The APEX tracker: unsupervised segmentation + tracking of objects and the arm on the colour stream.
#   workcell launch ros_ws/launch/apex.launch.yaml checkpoint:=models/apex_cpu/model.pt
#   ros2 launch apex_tracker apex.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
# Parameters come from $(dirname)/../config/apex.yaml
# (ros_ws/config in the checkout, share/apex_tracker/config when installed); the args below override them.
launch:
- arg:
    name: checkpoint
    default: ""
    description: "APEX checkpoint (model.pt); empty = the shipped model (share/apex_tracker/models/apex_cpu)"
- arg:
    name: threads
    default: "1"
    description: "torch threads for inference"
- arg:
    name: autostart
    default: "true"
    description: "configure and activate at start; false: the node waits unconfigured for `workcell lifecycle set <node> configure`"
- node:
    pkg: apex_tracker
    exec: apex_tracker
    name: apex_tracker
    output: screen
    param:
    - from: "$(dirname)/../config/apex.yaml"
    - name: checkpoint
      value: "$(var checkpoint)"
    - name: threads
      value: "$(var threads)"
    - name: autostart
      value: "$(var autostart)"
