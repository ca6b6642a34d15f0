# Tool synthesis (thesis ch. 3): the ~/imagine service (task image in, imagined tool mesh out) and the morph
# as markers on ~/markers.
#   workcell launch ros_ws/launch/tool_synthesis.launch.yaml
#   ros2 launch tool_synthesis tool_synthesis.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
# Parameters come from $(dirname)/../config/tool_synthesis.yaml
# (ros_ws/config in the checkout, share/tool_synthesis/config when installed); the args below override them.
launch:
- arg:
    name: checkpoint
    default: ""
    description: "tool-synthesis checkpoint (model.pt); empty = the shipped model (share/tool_synthesis/models/tool_synthesis_cpu)"
- arg:
    name: setup
    default: "task_driven"
    description: "task_driven | task_unaware: which trained setup imagines"
- arg:
    name: threads
    default: "1"
    description: "torch threads"
- node:
    pkg: tool_synthesis
    exec: tool_synthesis
    name: tool_synthesis
    output: screen
    param:
    - from: "$(dirname)/../config/tool_synthesis.yaml"
    - name: checkpoint
      value: "$(var checkpoint)"
    - name: setup
      value: "$(var setup)"
    - name: threads
      value: "$(var threads)"
