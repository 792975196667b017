#!/usr/bin/env bash
# Build and install eva_ros's interface packages into a venv that has ROS 2 Jazzy from
# PyPI wheels, from the .msg files kept in msg_docs/:
#   event_camera_msgs  EventPacket (field for field the drivers' type; on a machine with
#                      ROS from apt, install ros-jazzy-event-camera-msgs instead)
#   eva_ros_msgs       CollisionEstimate (the predictor's tracker state; no apt package:
#                      on such a machine, put the sources from --source into the workspace)
#   tf2_msgs           TFMessage only (/tf_static: the cameras' mounting), the text of ROS 2
#                      Jazzy's tf2_msgs/msg/TFMessage.msg, hence its type hash; tf2_msgs has
#                      no PyPI wheel (on a machine with ROS from apt: ros-jazzy-tf2-msgs,
#                      the whole package; its TF2Error, FrameGraph and LookupTransform are
#                      not built here, eva_ros uses none of them)
# Usage: tools/build_msgs.sh VENV [PACKAGE...]
#          with no PACKAGE, builds each package that is missing or out of date (does not
#          import, or its installed .msg differs from msg_docs/); named packages are
#          rebuilt unconditionally. A second run with nothing changed is a no-op.
#        tools/build_msgs.sh --source DIR [PACKAGE...]
#          only writes the packages' sources (package.xml, CMakeLists.txt, msg/) under DIR,
#          for a colcon workspace; with no PACKAGE, those that apt has no package of
#          (a partial tf2_msgs in a workspace would hide apt's whole one).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

# -- the packages (messages, dependencies, description), written once; in build order ---
all=(event_camera_msgs eva_ros_msgs tf2_msgs)
declare -A msgs=(
  [event_camera_msgs]='EventPacket'
  [eva_ros_msgs]='CollisionEstimate'
  [tf2_msgs]='TFMessage'
)
declare -A deps=(
  [event_camera_msgs]='std_msgs'
  [eva_ros_msgs]='std_msgs geometry_msgs'
  [tf2_msgs]='geometry_msgs'
)
declare -A about=(
  [event_camera_msgs]='EventPacket, field for field as published by ROS 2 event camera drivers'
  [eva_ros_msgs]='Messages of the eva_ros collision predictor: the tracker state and uncertainty'
  [tf2_msgs]='TFMessage of ROS 2 Jazzy tf2_msgs (only it), for a venv without that package'
)
# the apt package of each that has one (ROS 2 Jazzy from apt): --source leaves them out
declare -A apt=(
  [event_camera_msgs]='ros-jazzy-event-camera-msgs'
  [tf2_msgs]='ros-jazzy-tf2-msgs'
)

usage() { echo "usage: $0 VENV [PACKAGE...] | $0 --source DIR [PACKAGE...]" >&2; exit 2; }

# write_sources PKG DIR: DIR/PKG/{package.xml,CMakeLists.txt,msg/*.msg}
write_sources() {
  local pkg=$1 dir=$2/$1 m d files='' depend_xml='' find_cmake=''
  mkdir -p "$dir/msg"
  for m in ${msgs[$pkg]}; do
    cp "$root/msg_docs/$m.msg" "$dir/msg/$m.msg"
    files+=" \"msg/$m.msg\""
  done
  for d in ${deps[$pkg]}; do
    depend_xml+="  <depend>$d</depend>"$'\n'
    find_cmake+="find_package($d REQUIRED)"$'\n'
  done
  cat > "$dir/package.xml" <<XML
<?xml version="1.0"?>
<package format="3">
  <name>$pkg</name>
  <version>1.0.0</version>
  <description>${about[$pkg]}</description>
  <maintainer email="maintainers@eva-ros.dev">eva_ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
${depend_xml}  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
XML
  cat > "$dir/CMakeLists.txt" <<CMAKE
cmake_minimum_required(VERSION 3.16)
project($pkg)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
${find_cmake}rosidl_generate_interfaces(\${PROJECT_NAME}${files} DEPENDENCIES ${deps[$pkg]})
ament_export_dependencies(rosidl_default_runtime)
ament_package()
CMAKE
}

# up_to_date PKG: it imports, and every installed .msg is the one in msg_docs/
up_to_date() {
  local pkg=$1 m
  "$py" -c "import $pkg.msg" 2>/dev/null || return 1
  for m in ${msgs[$pkg]}; do
    cmp -s "$root/msg_docs/$m.msg" "$venv/share/$pkg/msg/$m.msg" || return 1
  done
}

build() {
  local pkg=$1 site found
  write_sources "$pkg" "$work/src"
  cmake -S "$work/src/$pkg" -B "$work/build/$pkg" -DCMAKE_PREFIX_PATH="$venv" \
    -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF \
    -DCMAKE_BUILD_TYPE=Release > "$work/$pkg-cmake.log" 2>&1 \
    || { cat "$work/$pkg-cmake.log"; exit 1; }
  cmake --build "$work/build/$pkg" -j 2 > "$work/$pkg-build.log" 2>&1 \
    || { tail -50 "$work/$pkg-build.log"; exit 1; }
  cmake --install "$work/build/$pkg" > /dev/null
  # rosidl installs the Python package under $venv/local/lib/... on some layouts: make
  # sure the interpreter finds it.
  site=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  found=$(find "$venv" -path "*/$pkg/__init__.py" -not -path "$site/*" | head -1 || true)
  if [ -n "$found" ] && ! "$py" -c "import $pkg" 2>/dev/null; then
    dirname "$(dirname "$found")" > "$site/$pkg.pth"
  fi
  for m in ${msgs[$pkg]}; do
    "$py" -c "from $pkg.msg import $m; $m()"
  done
  echo "$pkg built into $venv"
}

[ $# -ge 1 ] || usage
if [ "$1" = --source ]; then
  [ $# -ge 2 ] || usage
  out=$(mkdir -p "$2" && cd "$2" && pwd)
  shift 2
  if [ $# -eq 0 ]; then
    for pkg in "${all[@]}"; do
      [ -n "${apt[$pkg]:-}" ] || set -- "$@" "$pkg"
    done
  fi
  for pkg in "$@"; do
    [ -n "${msgs[$pkg]:-}" ] || { echo "unknown package '$pkg' (known: ${all[*]})" >&2; exit 2; }
    write_sources "$pkg" "$out"
    echo "$pkg sources in $out/$pkg"
  done
  exit 0
fi

venv=$(cd "$1" && pwd)
py="$venv/bin/python"
shift
if [ $# -gt 0 ]; then
  wanted=("$@")
else
  wanted=()
  for pkg in "${all[@]}"; do
    up_to_date "$pkg" || wanted+=("$pkg")
  done
  [ ${#wanted[@]} -gt 0 ] || exit 0
fi
for pkg in "${wanted[@]}"; do
  [ -n "${msgs[$pkg]:-}" ] || { echo "unknown package '$pkg' (known: ${all[*]})" >&2; exit 2; }
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The wheels' exported CMake files name the paths of the machine that built them (none
# left after the first run: grep finding nothing is not a failure).
pyinc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$py" -c 'import numpy; print(numpy.get_include())')
{ grep -rlE '/opt/python/cp311-cp311' "$venv/share" --include='*.cmake' 2>/dev/null || true; } \
  | while read -r f; do
    sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$pyinc#g" \
           -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$npinc#g" "$f"
done
export AMENT_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
# in order: a later package may depend on an earlier one
for pkg in "${all[@]}"; do
  for w in "${wanted[@]}"; do
    if [ "$w" = "$pkg" ]; then build "$pkg"; fi
  done
done
