#!/usr/bin/env bash
# THE test command of coop_dynamics (the README's, and what .ci/run calls).
#
#   scripts/test.sh                        # the whole suite: ruff check, ruff format --check, mypy, then pytest
#   scripts/test.sh test/ros -k harness    # arguments go to pytest (then no default 'test')
#   COOP_TEST_WORKERS=0 scripts/test.sh    # no xdist (one process); default 2 workers
#
# Brings the environment up to date (scripts/setup.sh), sources scripts/env.sh, runs pytest
# from the venv at the repository root with the per-test timeout from pytest.ini. Exits with
# pytest's code; "no tests collected" (pytest's 5) is a failure too.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

"$REPO/scripts/setup.sh"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
cd "$REPO"

if [ "$#" -eq 0 ]; then
    set -- test
fi
workers="${COOP_TEST_WORKERS:-2}"
xdist=()
if [ "$workers" != 0 ]; then
    xdist=(-n "$workers")
fi

if [ "$*" = "test" ]; then  # the whole suite: the lint and format steps first (ruff.toml)
    echo "[test] $COOP_VENV/bin/ruff check ."
    if ! "$COOP_VENV/bin/ruff" check .; then
        echo "[test] FAILED: ruff check found problems (see above)" >&2
        exit 1
    fi
    echo "[test] $COOP_VENV/bin/ruff format --check ."
    if ! "$COOP_VENV/bin/ruff" format --check .; then
        echo "[test] FAILED: files not in ruff's format (run: .venv/bin/ruff format .)" >&2
        exit 1
    fi
    # then the type check of the ROS-free core (mypy.ini: its files and settings)
    echo "[test] $COOP_VENV/bin/mypy --config-file mypy.ini"
    if ! "$COOP_VENV/bin/mypy" --config-file mypy.ini; then
        echo "[test] FAILED: mypy found type errors in the core (see above)" >&2
        exit 1
    fi
fi
echo "[test] $COOP_VENV/bin/python -m pytest -q ${xdist[*]} $*"
rc=0
"$COOP_VENV/bin/python" -m pytest -q "${xdist[@]}" "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "[test] FAILED: pytest collected no tests (exit code 5); that counts as a failure" >&2
elif [ "$rc" -ne 0 ]; then
    echo "[test] FAILED: pytest exited with $rc" >&2
fi
exit "$rc"
