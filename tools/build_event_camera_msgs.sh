#!/usr/bin/env bash
# Build and install the event_camera_msgs interface package into a venv that has ROS 2
# Jazzy from PyPI wheels, from the EventPacket.msg kept in msg_docs/. On a machine with
# ROS from apt, install ros-jazzy-event-camera-msgs instead; this script is not needed.
# Usage: tools/build_event_camera_msgs.sh VENV
set -euo pipefail
venv=$(cd "$1" && pwd)
root=$(cd "$(dirname "$0")/.." && pwd)
py="$venv/bin/python"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The wheels' exported CMake files name the paths of the machine that built them.
pyinc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$py" -c 'import numpy; print(numpy.get_include())')
grep -rlE '/opt/python/cp311-cp311' "$venv/share" --include='*.cmake' 2>/dev/null | while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$pyinc#g" \
         -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$npinc#g" "$f"
done

pkg="$work/event_camera_msgs"
mkdir -p "$pkg/msg"
cp "$root/msg_docs/EventPacket.msg" "$pkg/msg/EventPacket.msg"
cat > "$pkg/package.xml" <<'XML'
<?xml version="1.0"?>
<package format="3">
  <name>event_camera_msgs</name>
  <version>1.0.0</version>
  <description>EventPacket, field for field as published by ROS 2 event camera drivers</description>
  <maintainer email="maintainers@eva-ros.dev">eva_ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
XML
cat > "$pkg/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.16)
project(event_camera_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME} "msg/EventPacket.msg" DEPENDENCIES std_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
CMAKE

export AMENT_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
cmake -S "$pkg" -B "$work/build" -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" \
  -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$work/cmake.log" 2>&1 \
  || { cat "$work/cmake.log"; exit 1; }
cmake --build "$work/build" -j 2 > "$work/build.log" 2>&1 || { tail -50 "$work/build.log"; exit 1; }
cmake --install "$work/build" > /dev/null

# rosidl installs the Python package under $venv/local/lib/... on some layouts: make
# sure the interpreter finds it.
site=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
found=$(find "$venv" -path '*event_camera_msgs/__init__.py' -not -path "$site/*" | head -1 || true)
if [ -n "$found" ] && ! "$py" -c 'import event_camera_msgs' 2>/dev/null; then
  dirname "$(dirname "$found")" > "$site/event_camera_msgs.pth"
fi
"$py" -c 'from event_camera_msgs.msg import EventPacket; EventPacket()'
echo "event_camera_msgs built into $venv"
