# The bag recorder: records topics to a rosbag2 directory (MCAP storage + metadata.yaml).
#   workcell launch ros_ws/launch/record.launch.yaml output:=bags/run1 all:=true exclude:='^/rosout$'
#   workcell launch ros_ws/launch/record.launch.yaml topics:="/camera/camera/color/image_raw /tf_static" zstd:=true
#   ros2 launch workcell record.launch.yaml ...  (installed with colcon, on a ROS 2 Jazzy machine)
# Stop it with Ctrl-C (SIGINT) or SIGTERM: the bag is closed cleanly. After a crash, rebuild the
# bag with `workcell bag recover DIR` (at most the last flush_interval seconds are lost).
launch:
- arg:
    name: output
    default: ""
    description: "bag directory to create (must not exist); empty = bags/session_<UTC time>"
- arg:
    name: topics
    default: ""
    description: "topics to record, separated by spaces or commas (recorded once they appear)"
- arg:
    name: all
    default: "false"
    description: "record every topic, including topics that appear later"
- arg:
    name: exclude
    default: ""
    description: "regular expression of topics not to record (with all)"
- arg:
    name: zstd
    default: "false"
    description: "zstd chunk compression"
- arg:
    name: flush_interval
    default: "0.5"
    description: "close a chunk at least this often (s): the loss bound if the recorder is killed"
- node:
    pkg: workcell
    exec: recorder
    name: recorder
    output: screen
    param:
    - name: output
      value: "$(var output)"
    - name: topics
      value: "$(var topics)"
    - name: all
      value: $(var all)
    - name: exclude
      value: "$(var exclude)"
    - name: zstd
      value: $(var zstd)
    - name: flush_interval
      value: $(var flush_interval)
