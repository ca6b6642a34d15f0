# Two probe nodes in two processes: a talker publishing a 640x480 rgb8 test pattern and a
# vision_msgs/Detection3DArray, and a listener checking that both arrive intact.
#   workcell launch ros_ws/launch/probe.launch.yaml result_path:=/tmp/probe.json
#   ros2 launch workcell probe.launch.yaml        (installed with colcon, on a ROS 2 Jazzy machine)
# Parameter files are found relative to this file: $(dirname)/../config/ (ros_ws/config in the
# checkout, share/workcell/config when installed).
launch:
- arg:
    name: result_path
    default: ""
    description: "where the listener writes its JSON summary (empty = nowhere)"
- arg:
    name: rate_hz
    default: "10.0"
    description: "talker publishing rate in Hz"
- arg:
    name: expect_count
    default: "5"
    description: "intact messages of each kind after which the listener reports done"
- node:
    pkg: workcell
    exec: probe_talker
    name: probe_talker
    output: screen
    param:
    - from: "$(dirname)/../config/probe.yaml"
    - name: rate_hz
      value: "$(var rate_hz)"
- node:
    pkg: workcell
    exec: probe_listener
    name: probe_listener
    output: screen
    param:
    - from: "$(dirname)/../config/probe.yaml"
    - name: result_path
      value: "$(var result_path)"
    - name: expect_count
      value: "$(var expect_count)"
