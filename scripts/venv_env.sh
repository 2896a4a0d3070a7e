# Sourced (by env.sh and setup.sh): make the ros-jazzy-* wheels of a venv usable without their
# re-exec bootstrapper. Argument: the venv prefix.
_uav_venv="$1"
_uav_sp="$_uav_venv/lib/python3.11/site-packages"
export VIRTUAL_ENV="$_uav_venv"
case ":$PATH:" in *":$_uav_venv/bin:"*) ;; *) export PATH="$_uav_venv/bin:$PATH" ;; esac
_uav_libs="$_uav_venv/lib"
for _d in "$_uav_sp"/ros_*.libs; do [ -d "$_d" ] && _uav_libs="$_uav_libs:$_d"; done
export LD_LIBRARY_PATH="$_uav_libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# the bootstrapper .pth re-executes python once to set LD_LIBRARY_PATH; done above already
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
case ":${AMENT_PREFIX_PATH:-}:" in *":$_uav_venv:"*) ;; *)
  export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$_uav_venv" ;; esac
case ":${CMAKE_PREFIX_PATH:-}:" in *":$_uav_venv:"*) ;; *)
  export CMAKE_PREFIX_PATH="${CMAKE_PREFIX_PATH:+$CMAKE_PREFIX_PATH:}$_uav_venv" ;; esac
unset _uav_venv _uav_sp _uav_libs _d
