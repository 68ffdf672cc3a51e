#!/usr/bin/env bash
# Build the message package uav_goal_comm_interfaces (interfaces/uav_goal_comm_interfaces:
# ament_cmake + rosidl_generate_interfaces) against the ROS 2 Jazzy wheels of a venv with
# colcon, as a ROS 2 workspace builds it, into VENV/ros_ws (build/, log/ and an isolated
# install/uav_goal_comm_interfaces of its own, which test_ros_colcon_layout.py checks alone),
# and install the same build into the venv's prefix (`cmake --install --prefix`): the Python
# module into site-packages, the type support libraries into lib/ (the wheels' bootstrapper
# puts it on LD_LIBRARY_PATH), the .msg files and the ament index entries into share/. Then
# `from uav_goal_comm_interfaces.msg import Command` works in the venv, and so do
# `ros2 topic echo` and, with the venv on AMENT_PREFIX_PATH (bin/activate puts it there),
# `ros2 interface show uav_goal_comm_interfaces/msg/Command`.
#
# The build dependencies the wheels leave out are pinned in requirements.txt (setup.sh
# installs them first); see ../shared/recipes/custom-interfaces/README.md for why each is
# needed. Needs cmake (>= 3.8), make and a C/C++ compiler (Debian: cmake g++).
# Safe to re-run: it does nothing when the package's files, requirements.txt and this
# script have not changed since the last build and the module imports.
#
# With a third argument, the same for another message package's source folder (ament_cmake
# + rosidl: the jazzy tf2_msgs and composition_interfaces that build_ros_extras.sh unpacks),
# built with cmake alone into VENV/build/PACKAGE and installed into the venv (no colcon
# install of its own).
#
# ament bakes the compile-time prefix into share/PACKAGE/local_setup.sh (the default of
# AMENT_CURRENT_PREFIX): the venv's copy of that file names the colcon install, an equal
# install of the same build. The venv never sources it (bin/activate sets AMENT_PREFIX_PATH).
#
# usage: launch_scripts/build_interfaces.sh VENV CHECKOUT [PACKAGE_DIR]   (setup.sh runs it)
set -euo pipefail
self=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/$(basename "${BASH_SOURCE[0]}")
venv=$(cd "$1" && pwd)
root=$(cd "$2" && pwd)
if [[ -n ${3:-} ]]; then
  src=$(cd "$3" && pwd)
  pkg=$(basename "$src")
else
  pkg=uav_goal_comm_interfaces
  src=$root/interfaces/$pkg
fi
if [[ $pkg == uav_goal_comm_interfaces ]]; then
  ws=$venv/ros_ws  # colcon's: build/$pkg, install/$pkg, log/
  build=$ws/build/$pkg
else
  ws='' build=$venv/build/$pkg
fi
stamp=$venv/.${pkg}_build.sha256
python=$venv/bin/python

[[ -f $src/package.xml ]] || { echo "build_interfaces: no $src/package.xml" >&2; exit 1; }
want=$( (cd "$src" && find . -type f | LC_ALL=C sort | xargs sha256sum;
         sha256sum "$root/requirements.txt" "$self" "$(dirname "$self")/rosidl_wheels_fix.cmake" |
           cut -d' ' -f1) |
       sha256sum | cut -d' ' -f1)
if [[ $pkg == uav_goal_comm_interfaces ]]; then
  check="from $pkg.msg import Command, DecodedCommand, Ack, TtiRecord, RunStatus
from $pkg.msg import Schedule, AirState, SlotOutcome
from rclpy.serialization import serialize_message
serialize_message(Command())"
elif [[ -d $src/msg ]]; then
  check="import $pkg.msg"
else
  check="import $pkg.srv"
fi
imports() {
  (cd / && "$python" -c "$check") >/dev/null 2>&1
}
if [[ -f $stamp && $(cat "$stamp") == "$want" ]] && imports &&
   { [[ -z $ws ]] || [[ -f $ws/install/$pkg/share/$pkg/package.xml ]]; }; then
  echo "build_interfaces: $pkg in $venv is up to date"
  exit 0
fi
tools=(cmake make c++)
[[ -n $ws ]] && tools+=("$venv/bin/colcon")
for tool in "${tools[@]}"; do
  command -v "$tool" >/dev/null || {
    echo "build_interfaces: '$tool' not found; $pkg needs cmake, make and a C++ compiler" \
         "(Debian: apt-get install cmake g++)${ws:+ and colcon in the venv (requirements.txt)}" \
         >&2; exit 1; }
done

# a package that is not ours: the fix of the wheels' exported include directories comes in
# from outside (launch_scripts/rosidl_wheels_fix.cmake)
project_include=()
[[ $pkg != uav_goal_comm_interfaces ]] &&
  project_include=(-DCMAKE_PROJECT_INCLUDE="$(dirname "$self")/rosidl_wheels_fix.cmake")
echo "build_interfaces: building $pkg into $venv"
# a build folder CMake configured from another checkout's sources (a second worktree on the
# same venv) refuses this one's: start it afresh
if [[ -f $build/CMakeCache.txt ]] &&
   ! grep -qxF "CMAKE_HOME_DIRECTORY:INTERNAL=$src" "$build/CMakeCache.txt"; then
  rm -rf "$build"
fi
# (the build folder of the layout before colcon built this package, if any)
[[ -n $ws ]] && rm -rf "$venv/build/$pkg"
mkdir -p "$build"
log=$build/build.log
start=$SECONDS
# the underlay is the venv: the wheels' CMake packages and ament index (share/ament_index),
# ament_cmake through PATH's venv/bin; the generators run the venv's Python (FindPython3
# takes the active venv first)
build_and_install() {
  export AMENT_PREFIX_PATH=$venv VIRTUAL_ENV=$venv PATH=$venv/bin:$PATH
  local args=(-DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE="$python" -DBUILD_TESTING=OFF
              "${project_include[@]}")
  if [[ -n $ws ]]; then
    # colcon's own log of the build goes to $ws/log; its output to $log with the rest
    "$venv/bin/colcon" --log-base "$ws/log" build --base-paths "$src" \
      --build-base "$ws/build" --install-base "$ws/install" --event-handlers console_direct+ \
      --cmake-args "${args[@]}" &&
    cmake --install "$build" --prefix "$venv"
  else
    cmake -S "$src" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" "${args[@]}" &&
    cmake --build "$build" -j "$(nproc)" &&
    cmake --install "$build"
  fi
}
if ! (build_and_install) >"$log" 2>&1; then
  tail -n 30 "$log" >&2
  echo "build_interfaces: building $pkg failed (the whole log: $log)" >&2
  exit 1
fi
if ! imports; then
  echo "build_interfaces: $pkg built and installed, but '$python -c \"$check\"' fails:" >&2
  (cd / && "$python" -c "$check") >&2 || true
  exit 1
fi
echo "$want" >"$stamp"
echo "build_interfaces: ok, $pkg installed into $venv ($((SECONDS - start)) s)"
