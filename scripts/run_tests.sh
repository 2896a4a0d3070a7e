#!/usr/bin/env bash
# Run the test suite. As root with unshare available, inside a private network namespace that
# holds only `lo`, so no DDS packet can leave the machine even if a profile were wrong; otherwise
# on the loopback profile alone. Expects env.sh to be sourced (the Makefile does it).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
: "${FASTRTPS_DEFAULT_PROFILES_FILE:?source env.sh first (loopback DDS profile not set)}"
if [ "$(id -u)" = 0 ] && [ -z "${UAV_IN_NETNS:-}" ] && unshare -n true 2>/dev/null; then
  echo "[tests] running inside a private network namespace (only lo)"
  exec unshare -n env UAV_IN_NETNS=1 bash -c 'ip link set lo up && exec "$0" "$@"' \
    "$ROOT/scripts/run_tests.sh" "$@"
fi
[ -n "${UAV_IN_NETNS:-}" ] || echo "[tests] no private network namespace (needs root and unshare -n):" \
  "loopback profile and a DDS domain private to the run only"
# no test path given: the system tests in tests/ and every package's unit tests (src/<pkg>/test,
# which `colcon test` runs per package)
for arg in "$@"; do
  case "$arg" in -*) ;; *) [ -e "${arg%%::*}" ] && exec python -m pytest "$@" ;; esac
done
exec python -m pytest tests src/*/test "$@"
