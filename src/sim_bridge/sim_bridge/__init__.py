"""pybullet Franka Panda workcell with a RealSense-like RGB-D camera, ground truth and a pick-and-place action."""
