# Source me: `source env.sh`. Sets everything a shell needs after `make setup`:
# the venv, ROS library and Python paths, the workspace overlay, the loopback-only DDS profile.
_uav_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
# shellcheck disable=SC1091
source "$_uav_root/scripts/venv_env.sh" "${UAV_VENV:-$_uav_root/.venv}"
if [ -f "$_uav_root/install/local_setup.bash" ]; then
  # colcon's overlay: AMENT_PREFIX_PATH, PYTHONPATH, LD_LIBRARY_PATH of the workspace packages
  COLCON_CURRENT_PREFIX="$_uav_root/install" source "$_uav_root/install/local_setup.bash"
fi
# DDS stays on 127.0.0.1 (plus shared memory): see config/fastdds_loopback.xml. A graph split
# across hosts sets UAV_DDS_PROFILE to a LAN profile first (`ros2 run uav_common dds_profile`).
export FASTRTPS_DEFAULT_PROFILES_FILE="${UAV_DDS_PROFILE:-$_uav_root/config/fastdds_loopback.xml}"
export FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
export UAV_WS="$_uav_root"
# `ros2 run` / `ros2 launch` stand-in when no ROS 2 CLI is installed (the wheels bring none)
if ! command -v ros2 >/dev/null 2>&1 || [ "$(command -v ros2)" = "$_uav_root/scripts/bin/ros2" ]; then
  case ":$PATH:" in *":$_uav_root/scripts/bin:"*) ;; *) export PATH="$_uav_root/scripts/bin:$PATH" ;; esac
fi
unset _uav_root
