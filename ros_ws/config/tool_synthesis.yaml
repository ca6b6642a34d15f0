# Parameters of the tool_synthesis node (tool_synthesis/node.py NodeConfig; `ros2 param describe` gives each
# one's description). Standard ROS 2 parameter file.
/**/tool_synthesis:
  ros__parameters:
    checkpoint: ""             # empty = the shipped model (share/tool_synthesis/models/tool_synthesis_cpu)
    setup: task_driven         # task_driven | task_unaware
    threads: 1                 # torch threads
    max_steps: 10000           # activation-maximisation steps at most (thesis 10,000)
    threshold: 0.997           # stop when the success estimate reaches this (thesis gamma)
    lr: 0.01                   # step size eta (thesis 0.01)
    optimizer: adam            # adam | sgd
    morph_frames: 8            # meshes of the morph published on ~/markers
    frame_id: world            # frame of the markers
    marker_spacing_m: 0.6      # distance between the morph's markers along +x
