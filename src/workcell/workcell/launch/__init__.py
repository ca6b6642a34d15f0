"""ROS 2 YAML launch files -> separate processes (``workcell launch``), without ros2launch.

- ``resolve``: package/executable lookup through the ament index (shared with ``workcell run``);
- ``substitutions``: ``$(var x)``, ``$(env X default)``, ``$(find-pkg-share pkg)``, ``$(dirname)``, ...;
- ``loader``: the YAML launch format -> a ``LaunchPlan`` of ``NodeProcess`` specs (pure, testable);
- ``xml_format``: the XML launch format -> the same entities (``*.launch.xml``);
- ``runner``: start the processes, prefix their logs with the node name, stop them cleanly;
- ``session``: ``LaunchSession``, a ``workcell launch`` child process to drive from Python;
- ``cli``: the ``workcell launch`` command.
"""
