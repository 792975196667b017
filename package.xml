<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eva_ros</name>
  <version>0.1.0</version>
  <description>
    Real-time collision prediction for a drone from an event camera (Prophesee GenX320)
    and an RGB camera (Sony IMX219): event-only, RGB-only and self-attention fusion
    networks, publishing the predicted collision point and time to collision at 50 Hz.
  </description>
  <maintainer email="maintainers@eva-ros.dev">eva_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <!-- ROS packages: the message packages and rclpy, as the modules are named -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>event_camera_msgs</exec_depend>
  <exec_depend>eva_ros_msgs</exec_depend>
  <!-- Python libraries, one rosdep key each (test/test_declarations.py checks that every
       module eva_ros imports has one, and a requirement in requirements/). The -pip keys,
       and numba, llvmlite and onnx, come from requirements/ros-apt.txt in a venv on a
       machine with ROS from apt: README, "Machine with ROS 2 Jazzy from apt". -->
  <exec_depend>python3-llvmlite</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-onnx</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_copyright</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
