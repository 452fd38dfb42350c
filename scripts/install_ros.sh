#!/usr/bin/env bash
# Install ROS1 (Debian bookworm's ros_comm 1.15) for `ardemo robot` and make it importable from .venv.
# Debian ships rospy, actionlib, the message packages and rosmaster; it has no control_msgs (ardemo
# builds those action types from their message text at run time, with the real MD5 sums).
# On Ubuntu with a sourced ROS Noetic nothing needs installing: this script only adds the .pth file.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PKGS="python3-rospy python3-roslaunch python3-rosmaster rosout python3-actionlib python3-actionlib-msgs
python3-sensor-msgs python3-trajectory-msgs python3-std-msgs python3-genmsg python3-genpy python3-rosbag
python3-rostopic python3-rosnode python3-rosgraph"
if [ -z "${ROS_DISTRO:-}" ]; then
  missing=""
  for p in $PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  if [ -n "$missing" ]; then
    echo ">> installing ROS1 from Debian:$missing"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
  fi
  DIST=/usr/lib/python3/dist-packages
else
  DIST="$(python3 -c 'import rospy, os; print(os.path.dirname(os.path.dirname(rospy.__file__)))')"
fi
if [ -x .venv/bin/python ]; then
  SITE="$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  # appended after the venv's own site-packages, so the venv's packages keep precedence
  echo "$DIST" > "$SITE/ardemo-ros.pth"
  .venv/bin/python -c "import rospy, actionlib, genpy, rosgraph" \
    || { echo "error: rospy is not importable from .venv after the install" >&2; exit 1; }
fi
command -v rosmaster >/dev/null || { echo "error: rosmaster is not on PATH after the install" >&2; exit 1; }
