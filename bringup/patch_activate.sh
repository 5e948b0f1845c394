#!/usr/bin/env bash
# Appends the ROS environment to the virtual environment's activate script (idempotent: an older block is replaced):
# the venv is the ament prefix (wipe_msgs and every ROS package live in it), and discovery stays on
# this machine unless the user already chose otherwise (export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
# before activating to talk to other machines).
set -euo pipefail
venv=$(cd "$1" && pwd)
activate="$venv/bin/activate"
marker="# >>> table-wiping ROS environment >>>"
end="# <<< table-wiping ROS environment <<<"
sed -i "/^$marker\$/,/^$end\$/d" "$activate"   # replace an older block
cat >> "$activate" <<ACT

$marker
export AMENT_PREFIX_PATH="$venv\${AMENT_PREFIX_PATH:+:\$AMENT_PREFIX_PATH}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="\${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export FASTRTPS_DEFAULT_PROFILES_FILE="\${FASTRTPS_DEFAULT_PROFILES_FILE:-$(cd "$venv/.." && pwd)/wipe_ros/fastdds_discovery.xml}"
$end
ACT
