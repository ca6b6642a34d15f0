"""ROS 2 YAML launch files -> separate processes (``workcell launch``), without ros2launch.

- ``resolve``: package/executable lookup through the ament index (shared with ``workcell run``);
- ``substitutions``: ``$(var x)``, ``$(env X default)``, ``$(find-pkg-share pkg)``, ``$(dirname)``, ...;
- ``loader``: the YAML launch format -> a ``LaunchPlan`` of ``NodeProcess`` specs (pure, testable);
- ``runner``: start the processes, prefix their logs with the node name, stop them cleanly;
- ``cli``: the ``workcell launch`` command.
"""
