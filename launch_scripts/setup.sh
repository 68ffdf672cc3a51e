#!/usr/bin/env bash
# One-command set-up on a fresh Debian 12 / Python 3.11 machine with no ROS installed:
# creates .venv (or $UAV_GOAL_COMM_VENV), installs the pinned requirements (ROS 2 Jazzy
# wheels, torch CPU, ...) and the package itself in editable mode. Safe to re-run: it does
# nothing when requirements.txt and setup.py have not changed since the last success.
# It also makes the venv an ament prefix for the package (ament index marker,
# share/uav_goal_comm/{package.xml,config,launch_scripts}, lib/uav_goal_comm/<node>) and
# makes bin/activate put the venv on AMENT_PREFIX_PATH, as a colcon install/setup.bash would.
# It builds the message package uav_goal_comm_interfaces (interfaces/) with colcon into
# .venv/ros_ws (a colcon install of its own) and installs it into the venv
# (launch_scripts/build_interfaces.sh: needs cmake, make and g++; ~1 min, skipped when
# nothing changed), and the jazzy packages PyPI has no wheel of (build_ros_extras.sh:
# tf2_msgs and composition_interfaces built with cmake, launch and launch_ros installed;
# with --with-ros2cli also ros2launch and ros2interface) from ROS_JAZZY_SRC (default
# ../shared/vendor/ros-jazzy-extra-src.tar.gz beside the checkout), skipped when unchanged.
#
# usage: launch_scripts/setup.sh [--with-ros2cli]
#   --with-ros2cli   also install the real ROS 2 command line (ros2cli, ros2topic, ros2node,
#                    ros2run, ros2pkg, ros2param, ros2service, rosidl_runtime_py; jazzy, and
#                    ros2interface when the sources have it) from ROS2CLI_SRC (its tarball
#                    or unpacked directory, see ../shared/vendor/README.md), else from their
#                    public git repositories
set -euo pipefail

with_ros2cli=0
for arg in "$@"; do
  case $arg in
    --with-ros2cli) with_ros2cli=1 ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "setup: unknown argument '$arg' (see --help)" >&2; exit 2 ;;
  esac
done

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${UAV_GOAL_COMM_VENV:-$root/.venv}
python=${PYTHON:-python3}
stamp=$venv/.uav_goal_comm_setup.sha256

want=$(cat "$root/requirements.txt" "$root/setup.py" "$root/setup.cfg" | sha256sum | cut -d' ' -f1)
if [[ -f $stamp && $(cat "$stamp") == "$want" ]] &&
   "$venv/bin/python" -c 'import rclpy, torch, uav_goal_comm' 2>/dev/null; then
  bash "$root/launch_scripts/build_interfaces.sh" "$venv" "$root"
  if [[ $with_ros2cli == 0 || -x $venv/bin/ros2 ]]; then
    extras=()
    [[ $with_ros2cli == 1 ]] && extras=(--with-ros2cli)
    bash "$root/launch_scripts/build_ros_extras.sh" "$venv" "$root" "${extras[@]}"
    echo "setup: $venv is up to date"
    exit 0
  fi
  up_to_date=1
fi

if ! "$python" -c 'import sys; assert sys.version_info[:2] >= (3, 10)' 2>/dev/null; then
  echo "setup: need Python >= 3.10 as '$python' (set PYTHON=...)" >&2
  exit 1
fi

pip=("$venv/bin/python" -m pip install --quiet --disable-pip-version-check)
if [[ -z ${up_to_date:-} ]]; then
  echo "setup: creating/updating $venv"
  [[ -x $venv/bin/python ]] || "$python" -m venv "$venv"
  "${pip[@]}" --upgrade pip
  "${pip[@]}" -r "$root/requirements.txt"
  "${pip[@]}" --no-deps --no-build-isolation -e "$root"
  bash "$root/launch_scripts/ament_prefix.sh" "$venv" "$root"
  bash "$root/launch_scripts/build_interfaces.sh" "$venv" "$root"
  bash "$root/launch_scripts/build_ros_extras.sh" "$venv" "$root"
  "$venv/bin/python" -c 'import rclpy, torch, numpy, gymnasium, uav_goal_comm; print("setup: ok, torch", torch.__version__, "numpy", numpy.__version__)'
fi

if [[ $with_ros2cli == 1 ]]; then
  cli_pkgs=(rosidl_runtime_py ros2cli ros2topic ros2node ros2pkg ros2run ros2param ros2service)
  if [[ -n ${ROS2CLI_SRC:-} ]]; then
    src=$ROS2CLI_SRC
    if [[ -f $src ]]; then  # the tarball of ../shared/vendor
      unpacked=$(mktemp -d)
      trap 'rm -rf "$unpacked"' EXIT
      tar xzf "$src" -C "$unpacked"
      src=$unpacked
    fi
    for p in "${cli_pkgs[@]}"; do
      [[ -f $src/$p/setup.py ]] || { echo "setup: ROS2CLI_SRC=$ROS2CLI_SRC has no $p/setup.py" >&2; exit 1; }
    done
    # ros2interface (`ros2 interface show`): installed when the sources have it
    if [[ -f $src/ros2interface/setup.py ]]; then
      cli_pkgs+=(ros2interface)
    else
      echo "setup: ROS2CLI_SRC=$ROS2CLI_SRC has no ros2interface/: it comes from" \
           "ROS_JAZZY_SRC (build_ros_extras.sh)"
    fi
    echo "setup: installing the ROS 2 CLI (jazzy) from $ROS2CLI_SRC"
    for p in "${cli_pkgs[@]}"; do
      PYTHONWARNINGS=ignore "${pip[@]}" --no-deps --no-build-isolation "$src/$p"
    done
  else
    echo "setup: installing the ROS 2 CLI (jazzy) from its git repositories (ROS2CLI_SRC unset)"
    for p in "${cli_pkgs[@]}" ros2interface; do
      if [[ $p == rosidl_runtime_py ]]; then url=git+https://github.com/ros2/rosidl_runtime_py@jazzy
      else url="git+https://github.com/ros2/ros2cli@jazzy#subdirectory=$p"; fi
      PYTHONWARNINGS=ignore "${pip[@]}" --no-deps --no-build-isolation "$url"
    done
  fi
  # ros2launch (`ros2 launch`) and ros2interface from the jazzy sources of ROS_JAZZY_SRC
  bash "$root/launch_scripts/build_ros_extras.sh" "$venv" "$root" --with-ros2cli
  AMENT_PREFIX_PATH=$venv "$venv/bin/ros2" pkg prefix uav_goal_comm >/dev/null
  echo "setup: ok, ros2 in $venv/bin (source $venv/bin/activate, then ros2 run uav_goal_comm bs_agent)"
fi
echo "$want" > "$stamp"
