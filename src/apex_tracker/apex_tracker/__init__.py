"""APEX: unsupervised segmentation and tracking of objects and the robot arm in video, served as a ROS 2 node."""
