"""Shared library of the workcell stack: constants of the ROS contract, typed records, message conversions, metrics, datasets, bags, launch and the workcell command."""
