#!/usr/bin/env bash
# One-command set-up on a fresh Debian 12 / Python 3.11 machine with no ROS installed:
# creates .venv (or $UAV_GOAL_COMM_VENV), installs the pinned requirements (ROS 2 Jazzy
# wheels, torch CPU, ...) and the package itself in editable mode. Safe to re-run: it does
# nothing when requirements.txt and setup.py have not changed since the last success.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${UAV_GOAL_COMM_VENV:-$root/.venv}
python=${PYTHON:-python3}
stamp=$venv/.uav_goal_comm_setup.sha256

want=$(cat "$root/requirements.txt" "$root/setup.py" "$root/setup.cfg" | sha256sum | cut -d' ' -f1)
if [[ -f $stamp && $(cat "$stamp") == "$want" ]] &&
   "$venv/bin/python" -c 'import rclpy, torch, uav_goal_comm' 2>/dev/null; then
  echo "setup: $venv is up to date"
  exit 0
fi

if ! "$python" -c 'import sys; assert sys.version_info[:2] >= (3, 10)' 2>/dev/null; then
  echo "setup: need Python >= 3.10 as '$python' (set PYTHON=...)" >&2
  exit 1
fi

echo "setup: creating/updating $venv"
[[ -x $venv/bin/python ]] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/requirements.txt"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e "$root"
"$venv/bin/python" -c 'import rclpy, torch, numpy, gymnasium, uav_goal_comm; print("setup: ok, torch", torch.__version__, "numpy", numpy.__version__)'
echo "$want" > "$stamp"
