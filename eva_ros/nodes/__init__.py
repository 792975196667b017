"""The ROS 2 nodes, the only rclpy code: predictor, replayer, their DDS set-up, the demo."""
