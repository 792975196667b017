"""The ROS 2 nodes of eva_ros: the only modules that import rclpy."""
