#!/usr/bin/env bash
# One-command setup from nothing: virtual environment, pinned requirements, wheel CMake repair,
# colcon build. Idempotent: with nothing changed a second run only checks (a few seconds).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${UAV_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
STAMP_DIR="$VENV/.uav_stamps"

log() { printf '[setup] %s\n' "$*"; }
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }

if [ ! -x "$VENV/bin/python" ]; then
  log "creating virtual environment $VENV"
  "$PY" -m venv "$VENV"
fi
mkdir -p "$STAMP_DIR"

req_hash=$(hash_of requirements.txt requirements-dev.txt)
if [ "$(cat "$STAMP_DIR/requirements" 2>/dev/null)" != "$req_hash" ]; then
  log "installing requirements-dev.txt (runtime + tests; torch is the CPU wheel pinned there)"
  # (the local wheel mirrors print one warning per package they lack: filtered out)
  "$VENV/bin/pip" install --disable-pip-version-check -q -r requirements-dev.txt 2>&1 \
    | { grep -v "^WARNING: Location 'file://" || true; }
  [ "${PIPESTATUS[0]}" -eq 0 ] || { log "pip install failed"; exit 1; }
  echo "$req_hash" > "$STAMP_DIR/requirements"
else
  log "requirements up to date"
fi

# The wheels' CMake exports name the include dirs of the container they were built in.
"$VENV/bin/python" scripts/fix_wheel_cmake.py "$VENV"

# colcon build only when a package's sources changed since the last successful build.
src_hash=$(find src vendor colcon.meta -type f -not -name '*.pyc' -not -path '*/__pycache__/*' \
  -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
if [ "$(cat "$STAMP_DIR/colcon" 2>/dev/null)" != "$src_hash" ] || [ ! -f install/setup.bash ]; then
  log "colcon build"
  # shellcheck disable=SC1091
  source "$ROOT/scripts/venv_env.sh" "$VENV"
  # vendored interfaces (vendor/README.md) only where the underlay lacks them
  paths=(src/*)
  if ! "$VENV/bin/python" -c 'import tf2_msgs' 2>/dev/null || [ -d install/tf2_msgs ]; then
    paths+=(vendor/tf2_msgs)
  fi
  colcon --log-base log build --symlink-install --build-base build --install-base install \
    --paths "${paths[@]}" \
    --event-handlers console_cohesion- status- --cmake-args -DBUILD_TESTING=OFF \
    -DPython3_EXECUTABLE="$VENV/bin/python"
  echo "$src_hash" > "$STAMP_DIR/colcon"
else
  log "workspace build up to date"
fi
log "done; now: source env.sh"
