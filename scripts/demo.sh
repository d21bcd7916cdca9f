#!/usr/bin/env bash
# Set up and run the paper's example end to end (plant + reference + id_node + recorder in one
# process): prints the capacity and the tracking error, leaves the bag and figures behind.
#
#   scripts/demo.sh [demo options...]      # options go to the installed `demo` executable
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

"$REPO/scripts/setup.sh"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"

exec "$COOP_INSTALL_PREFIX/lib/coop_dynamics/demo" "$@"
