"""Small tools: probe nodes that check the ROS plumbing end to end."""
