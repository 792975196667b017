"""eva_ros: RGB-event fusion collision prediction for drones (ROS 2 Jazzy).

The pure core (decoding, windowing, models, simulation, evaluation) never imports
rclpy; only the modules in ``eva_ros.nodes`` do.
"""

__version__ = '0.1.0'
