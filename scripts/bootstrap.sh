#!/usr/bin/env bash
# Set up bezier_leap from nothing, idempotently:
#   1. .venv with the pinned requirements (ROS 2 Jazzy PyPI wheels, casadi, pin, mujoco, ...)
#   2. rewrite the wheel builder's paths in the ROS cmake exports to this venv
#   3. build the interface package msg_defs/ and install it into the venv prefix
#   4. install the bezier_leap package itself (editable) so .venv/bin/bezier_leap and the node
#      executables run with nothing sourced.
# Each step is skipped when its inputs have not changed (stamps in .venv/.stamps), so a second
# run takes seconds. A failing step stops the script and names itself.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BEZIER_LEAP_VENV:-$ROOT/.venv}"
PY_BASE="${PYTHON:-python3}"
STAMPS="$VENV/.stamps"
BUILD="$ROOT/build/msg_defs"

step=""
fail() { echo "bootstrap: FAILED at step '$step' (see output above)" >&2; exit 1; }
trap fail ERR
say() { echo "bootstrap: $*"; }

hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }
stamp_ok() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
stamp_set() { mkdir -p "$STAMPS"; echo "$2" > "$STAMPS/$1"; }

# --- 1. venv and requirements -------------------------------------------------------------
step="create venv"
if [ ! -x "$VENV/bin/python" ]; then
  say "creating $VENV"
  "$PY_BASE" -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 required (the ROS wheels are cp311), got %s" % sys.version' 
  "$PY_BASE" -m venv "$VENV"
fi
PY="$VENV/bin/python"
# pip on a terminal shows its own progress (what it collects, download bars, what it installs);
# elsewhere (CI, a pipe) its output goes to build/pip.log, shown when pip fails. Either way the
# warnings about local indexes that this machine's pip config names but that may not exist (one
# per package) are left out.
run_pip() {
  mkdir -p "$ROOT/build"
  if [ -t 1 ]; then
    # stdout stays the terminal (pip draws its progress there); stderr goes through the filter
    { "$PY" -m pip --disable-pip-version-check "$@" 2>&1 1>&3 3>&- \
        | { grep -v "^WARNING: Location" || true; } >&2; } 3>&1
  else
    "$PY" -m pip --disable-pip-version-check "$@" > "$ROOT/build/pip.log" 2>&1 \
      || { grep -v "^WARNING: Location" "$ROOT/build/pip.log" | tail -40 >&2; return 1; }
  fi
}

step="install requirements"
req_hash="$(hash_of "$ROOT/requirements.txt" "$ROOT/constraints.txt")"
if ! stamp_ok requirements "$req_hash"; then
  say "installing pinned requirements (cold: about a minute)"
  run_pip install -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt"
  rm -f "$STAMPS/cmake_exports" "$STAMPS/msg_defs" "$STAMPS/package"
  stamp_set requirements "$req_hash"
fi

# --- 2. cmake exports ------------------------------------------------------------------------
# The wheels' rosidl_generator_py exports name the wheel builder's Python include dirs
# (/opt/python/cp311-cp311/...); point them at this interpreter and this venv's numpy.
step="rewrite ROS cmake exports"
if ! stamp_ok cmake_exports "$req_hash"; then
  py_include="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  site="$("$PY" -c 'import numpy, os; print(os.path.dirname(os.path.dirname(numpy.__file__)))')"
  n=0
  for f in "$VENV"/share/*/cmake/export_*__rosidl_generator_pyExport.cmake; do
    [ -f "$f" ] || continue
    sed -i "s#/opt/python/cp311-cp311/include/python3.11#${py_include}#g; s#/opt/python/cp311-cp311/lib/python3.11/site-packages#${site}#g" "$f"
    n=$((n + 1))
  done
  if grep -l "/opt/python/cp311" "$VENV"/share/*/cmake/export_*__rosidl_generator_pyExport.cmake >/dev/null 2>&1; then
    echo "bootstrap: some cmake exports still name /opt/python" >&2; false
  fi
  say "rewrote $n cmake export files"
  stamp_set cmake_exports "$req_hash"
fi

# --- 3. interface package ---------------------------------------------------------------------
step="build msg_defs (bezier_leap_msgs)"
msg_hash="$(cd "$ROOT/msg_defs" && find . -type f | LC_ALL=C sort | xargs cat | sha256sum | cut -d' ' -f1)-$req_hash"
if ! stamp_ok msg_defs "$msg_hash" || ! "$PY" -c 'import bezier_leap_msgs.msg' >/dev/null 2>&1; then
  say "building the interface package into $VENV (about 30 s)"
  rm -rf "$BUILD"; mkdir -p "$BUILD"
  (
    export AMENT_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
    cd "$BUILD"
    cmake "$ROOT/msg_defs" -DCMAKE_INSTALL_PREFIX="$VENV" -DCMAKE_PREFIX_PATH="$VENV" \
      -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > cmake.log 2>&1 \
      || { tail -40 cmake.log; exit 1; }
    make -j"$(nproc)" > make.log 2>&1 || { tail -60 make.log; exit 1; }
    make install > install.log 2>&1 || { tail -40 install.log; exit 1; }
  )
  "$PY" -c 'import bezier_leap_msgs.msg, bezier_leap_msgs.srv, bezier_leap_msgs.action'
  stamp_set msg_defs "$msg_hash"
fi

# --- 4. the package itself ----------------------------------------------------------------------
step="install bezier_leap (editable)"
# the editable install maps the top-level packages that exist when it runs: a new package
# (a directory with __init__.py) means reinstalling
pkg_list="$(cd "$ROOT" && ls -d */__init__.py 2>/dev/null | sha256sum | cut -d' ' -f1)"
pkg_hash="$(hash_of "$ROOT/setup.py" "$ROOT/setup.cfg" "$ROOT/pyproject.toml" "$ROOT/package.xml")-$pkg_list-$req_hash"
if ! stamp_ok package "$pkg_hash" || [ ! -x "$VENV/bin/bezier_leap" ]; then
  say "installing bezier_leap into $VENV"
  run_pip install --no-deps --no-build-isolation -e "$ROOT"
  stamp_set package "$pkg_hash"
fi

step="check"
"$VENV/bin/bezier_leap" --help > /dev/null
say "ready: $VENV (bezier_leap, planner_node, controller_node, hw_bridge in $VENV/bin)"
