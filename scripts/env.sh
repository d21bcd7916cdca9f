# shellcheck shell=bash
# Environment for running coop_dynamics from this work tree (tests, CI, demo, a shell):
#
#   scripts/setup.sh && source scripts/env.sh
#
# Exports:
#   COOP_REPO            the repository root
#   COOP_VENV            $COOP_REPO/.venv (its bin/ is put first on PATH)
#   COOP_INSTALL_PREFIX  $COOP_REPO/install/coop_dynamics (executables in lib/coop_dynamics/)
#   AMENT_PREFIX_PATH    the venv prefix (where the ROS wheels keep share/ and the ament
#                        index), set BEFORE install/setup.bash, which prepends the workspace
#   ROS_LOG_DIR          a fresh temporary folder (rclpy.init() writes a log file per process)
#   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   no multicast, unicast on loopback only
# and sources install/setup.bash (PYTHONPATH, AMENT_PREFIX_PATH, COLCON_PREFIX_PATH).
# ROS_DOMAIN_ID is left alone: the test harness picks one per test process.
# Safe under `set -euo pipefail` (install/setup.bash is not; it is sourced with +u).

_coop_env_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export COOP_REPO="$_coop_env_repo"
export COOP_VENV="$COOP_REPO/.venv"
export COOP_INSTALL_PREFIX="$COOP_REPO/install/coop_dynamics"

# Set by the ROS wheels' interpreter bootstrap; one inherited from another venv's python
# would stop ours from setting LD_LIBRARY_PATH, and rclpy would not import.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

export AMENT_PREFIX_PATH="$COOP_VENV"
export ROS_LOG_DIR
ROS_LOG_DIR="$(mktemp -d "${TMPDIR:-/tmp}/coop_dynamics_ros_log.XXXXXX")"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

case ":${PATH:-}:" in
    *":$COOP_VENV/bin:"*) ;;
    *) export PATH="$COOP_VENV/bin${PATH:+:$PATH}" ;;
esac

if [ -f "$COOP_REPO/install/setup.bash" ]; then
    case "$-" in
        *u*) _coop_env_nounset=1 ;;
        *) _coop_env_nounset=0 ;;
    esac
    set +u
    # shellcheck disable=SC1091
    . "$COOP_REPO/install/setup.bash"
    if [ "$_coop_env_nounset" = 1 ]; then
        set -u
    fi
    unset _coop_env_nounset
else
    echo "scripts/env.sh: $COOP_REPO/install/setup.bash not found: run scripts/setup.sh first" >&2
fi
unset _coop_env_repo
