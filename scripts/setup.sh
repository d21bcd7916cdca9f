#!/usr/bin/env bash
# Make or update the development environment of coop_dynamics on a machine without ROS.
#
#   1. .venv/ at the repository root (python3 -m venv; COOP_PYTHON=... picks another python)
#   2. pip install -r requirements/ros.txt -r requirements/test.txt   (the ROS 2 Jazzy wheels,
#      colcon, pytest, the oracles); skipped while those files are unchanged (hash in .venv/)
#   3. colcon build --base-paths . coop_dynamics_interfaces --build-base build --install-base install,
#      run from the repository root, as a ROS user would: builds coop_dynamics_interfaces
#      (ament_cmake, srv/QueryCapacity.srv: needs cmake >= 3.21 and a C/C++ compiler) and
#      coop_dynamics (ament_python); gives install/setup.bash and
#      install/coop_dynamics/lib/coop_dynamics/<executable>; skipped while no build input
#      (setup.py, setup.cfg, package.xml, resource/, coop_dynamics/, msg_adapters/, config/,
#      bags/, coop_dynamics_interfaces/) changed (hash in build/)
#   4. pip install -e . into the venv, so .venv/bin/coop-dynamics runs the source tree (this
#      also compiles the optional C kernel in place); skipped while setup.py/setup.cfg/
#      package.xml and the kernel's C sources (dynamics/*.c, *.h, csrc/) are unchanged and the compiled kernel is there
#
# Idempotent, safe to run again (and concurrently: a lock serialises runs). Afterwards:
#   source scripts/env.sh
# Options (environment): COOP_PYTHON (interpreter for the venv, default python3),
#   COOP_SETUP_FORCE=1 (redo every step).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$REPO/.venv"
VPY="$VENV/bin/python"
PYTHON="${COOP_PYTHON:-python3}"
FORCE="${COOP_SETUP_FORCE:-0}"
cd "$REPO"

log() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f s", b - a }'; }
sha() { sha256sum | cut -d' ' -f1; }

T_START="$(now)"

# The ROS wheels re-execute the interpreter once, guarded by this variable: one inherited
# from another venv's python would skip that and break the rclpy import.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE PYTHONHOME

# One setup at a time in this work tree (two test runs started together would otherwise
# build into the same build/ and install/).
exec 9>"$REPO/.setup.lock"
if ! flock -n 9; then
    log "another scripts/setup.sh is running in $REPO; waiting for it"
    flock 9
fi

# --- 1. virtual environment -------------------------------------------------------------
if [ -x "$VPY" ] && "$VPY" -c 'import sys' >/dev/null 2>&1; then
    log "venv: $VENV exists ($("$VPY" -c 'import sys; print("Python %d.%d.%d" % sys.version_info[:3])'))"
else
    command -v "$PYTHON" >/dev/null 2>&1 || die "no '$PYTHON' on PATH (set COOP_PYTHON)"
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' \
        || die "$PYTHON is $("$PYTHON" -V 2>&1); coop_dynamics needs Python >= 3.10"
    t="$(now)"
    rm -rf "$VENV"
    "$PYTHON" -m venv "$VENV" \
        || die "python3 -m venv failed (on Debian/Ubuntu: apt-get install python3-venv)"
    log "venv: created $VENV with $("$VPY" -V 2>&1) in $(since "$t")"
fi

# --- 2. requirements ----------------------------------------------------------------------
req_hash="$( { "$VPY" -c 'import sys; print(sys.version)'
               cat requirements/ros.txt requirements/test.txt; } | sha)"
req_stamp="$VENV/.coop_requirements.sha256"
if [ "$FORCE" != 1 ] && [ -f "$req_stamp" ] && [ "$(cat "$req_stamp")" = "$req_hash" ]; then
    log "pip: requirements/ros.txt and requirements/test.txt unchanged, skipping pip"
else
    t="$(now)"
    log "pip: installing requirements/ros.txt requirements/test.txt (a few minutes on a cold cache)"
    "$VPY" -m pip install --disable-pip-version-check --no-input --progress-bar off -q \
        -r requirements/ros.txt -r requirements/test.txt
    "$VPY" -c 'import rclpy, std_msgs.msg' \
        || die "rclpy does not import in $VENV after the install"
    echo "$req_hash" > "$req_stamp"
    rm -f "$VENV/.coop_editable.sha256"   # reinstall the package into the new set
    log "pip: done in $(since "$t")"
fi
[ -x "$VENV/bin/colcon" ] || die "$VENV/bin/colcon missing (COOP_SETUP_FORCE=1 $0 reinstalls)"

# --- 3. colcon build ----------------------------------------------------------------------
# Inputs of the build: the package metadata and every file it installs or byte-compiles.
build_inputs=()
for p in setup.py setup.cfg package.xml resource coop_dynamics msg_adapters config bags coop_dynamics_interfaces; do
    [ -e "$p" ] && build_inputs+=("$p")
done
build_hash="$( { echo "$req_hash"
                 find "${build_inputs[@]}" -type f ! -name '*.pyc' ! -path '*/__pycache__/*' \
                      -print0 | sort -z | xargs -0 -r sha256sum; } | sha)"
build_stamp="$REPO/build/.coop_build_inputs.sha256"
# the interfaces package alone (cmake + compilers, ~25 s cold): rebuilt only when its own files change
interfaces_hash="$( { echo "$req_hash"
                      find coop_dynamics_interfaces -type f -print0 | sort -z | xargs -0 -r sha256sum; } | sha)"
interfaces_stamp="$REPO/build/.coop_interfaces_inputs.sha256"
install_ok=0
[ -f install/setup.bash ] && [ -f install/coop_dynamics/share/coop_dynamics/package.xml ] \
    && [ -f install/coop_dynamics_interfaces/share/coop_dynamics_interfaces/package.xml ] \
    && install_ok=1
if [ "$FORCE" != 1 ] && [ "$install_ok" = 1 ] && [ -f "$build_stamp" ] \
        && [ "$(cat "$build_stamp")" = "$build_hash" ]; then
    log "colcon: build inputs unchanged, install/ is up to date, skipping colcon build"
else
    t="$(now)"
    # A clean environment for the build: nothing sourced (no underlay workspace).
    build_env=(env -u PYTHONPATH -u COLCON_PREFIX_PATH -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH
               -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u PYTHONDONTWRITEBYTECODE
               "PATH=$VENV/bin:$PATH")
    # the interfaces package (ament_cmake) is built with the system's cmake and compilers
    cmake_version="$(cmake --version 2>/dev/null | sed -n 's/^cmake version \([0-9][0-9.]*\).*/\1/p')" || true
    [ -n "$cmake_version" ] \
        || die "no cmake on PATH: coop_dynamics_interfaces (an ament_cmake package) needs cmake >= 3.21 (on Debian/Ubuntu: apt-get install cmake g++)"
    printf '%s\n3.21\n' "$cmake_version" | sort -V -C -r \
        || die "cmake $cmake_version is too old: coop_dynamics_interfaces needs cmake >= 3.21"
    command -v "${CXX:-c++}" >/dev/null 2>&1 \
        || die "no C++ compiler (${CXX:-c++}): coop_dynamics_interfaces needs one (on Debian/Ubuntu: apt-get install g++)"
    # the repository root is the package coop_dynamics (colcon does not look inside a package):
    # coop_dynamics_interfaces/ is a second base path
    listed="$("${build_env[@]}" "$VENV/bin/colcon" list --base-paths . coop_dynamics_interfaces)"
    case "$listed" in
        *"coop_dynamics	"*"(ros.ament_python)"*) ;;
        *) die "colcon does not find the package coop_dynamics (ros.ament_python) in $REPO; colcon list said: '$listed'" ;;
    esac
    case "$listed" in
        *"coop_dynamics_interfaces	"*"(ros.ament_cmake)"*) ;;
        *) die "colcon does not find the package coop_dynamics_interfaces (ros.ament_cmake) in $REPO/coop_dynamics_interfaces; colcon list said: '$listed'" ;;
    esac
    log "colcon: found $(echo "$listed" | awk -F'\t' '{printf "%s%s %s", (NR > 1 ? ", " : ""), $1, $3}'); building (cmake $cmake_version)"
    skip=()
    if [ "$FORCE" != 1 ] && [ -f install/coop_dynamics_interfaces/share/coop_dynamics_interfaces/package.xml ] \
            && [ -f "$interfaces_stamp" ] && [ "$(cat "$interfaces_stamp")" = "$interfaces_hash" ]; then
        skip=(--packages-skip coop_dynamics_interfaces)
        log "colcon: coop_dynamics_interfaces unchanged since its last build, skipping it"
    fi
    rm -f "$interfaces_stamp"
    # colcon's ament_python build copies the package over what an earlier build left: a module deleted from the
    # source (e.g. dynamics/kernel_control.py) would stay importable in install/ (and build/), and the install
    # would not be the source tree. Start coop_dynamics' copies afresh (a few seconds; the interfaces are kept).
    rm -rf build/coop_dynamics/build build/coop_dynamics/coop_dynamics.egg-info \
        install/coop_dynamics/lib/python3*/site-packages/coop_dynamics \
        install/coop_dynamics/lib/python3*/site-packages/msg_adapters
    "${build_env[@]}" "$VENV/bin/colcon" build \
        --base-paths . coop_dynamics_interfaces --build-base build --install-base install \
        "${skip[@]}" --event-handlers summary+ status- terminal_title- desktop_notification-
    ls install/coop_dynamics_interfaces/lib/python3*/site-packages/coop_dynamics_interfaces/srv/_query_capacity.py \
        >/dev/null 2>&1 || die "colcon built coop_dynamics_interfaces, but its Python module (srv/_query_capacity.py) is not in install/coop_dynamics_interfaces"
    echo "$interfaces_hash" > "$interfaces_stamp"
    echo "$build_hash" > "$build_stamp"
    log "colcon: built into $REPO/install in $(since "$t")"
fi

# --- 4. the package itself in the venv ----------------------------------------------------
# (the editable install also compiles the C kernel in place, coop_dynamics/dynamics/_chain_kernel*.so,
# so a changed C source redoes it)
editable_hash="$( { echo "$req_hash"; cat setup.py setup.cfg package.xml coop_dynamics/dynamics/*.c \
                       coop_dynamics/dynamics/*.h coop_dynamics/dynamics/csrc/*.[ch] 2>/dev/null; } | sha)"
editable_stamp="$VENV/.coop_editable.sha256"
kernel_ok=1
if command -v "${CC:-gcc}" >/dev/null 2>&1 && ! ls coop_dynamics/dynamics/_chain_kernel*.so >/dev/null 2>&1; then
    kernel_ok=0
fi
if [ "$FORCE" != 1 ] && [ -x "$VENV/bin/coop-dynamics" ] && [ -f "$editable_stamp" ] \
        && [ "$(cat "$editable_stamp")" = "$editable_hash" ] && [ "$kernel_ok" = 1 ]; then
    log "pip: coop_dynamics already installed in the venv (editable), skipping"
else
    t="$(now)"
    "$VPY" -m pip install --disable-pip-version-check --no-input --progress-bar off -q \
        --no-build-isolation --use-pep517 -e .
    echo "$editable_hash" > "$editable_stamp"
    log "pip: installed coop_dynamics into the venv (editable) in $(since "$t")"
fi

log "ready in $(since "$T_START"): venv $VENV, install prefix $REPO/install/coop_dynamics"
log "executables: $(ls "$REPO/install/coop_dynamics/lib/coop_dynamics" | tr '\n' ' ')"
log "interfaces: $(cd "$REPO/coop_dynamics_interfaces" && ls srv/*.srv action/*.action 2>/dev/null | sed 's/\.[a-z]*$//' | tr '\n' ' ')(install/coop_dynamics_interfaces)"
log "next: source scripts/env.sh   (or run scripts/test.sh / scripts/demo.sh)"
