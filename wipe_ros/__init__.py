"""ROS plumbing shared by the nodes (message conversions); the science stays in the ROS-free packages."""
