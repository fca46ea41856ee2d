#!/usr/bin/env bash
# Turn a fresh clone on a bare Debian 12 machine into a working ROS 2 Jazzy environment in
# .venv: the Python distribution (editable), the msgs_spec interface package built and
# installed into the venv prefix, and the `ros2 run` entries. Idempotent: each part is redone
# only when its inputs changed (stamps hold their hashes), so a second run takes seconds.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
start=$(date +%s)

die() { echo "setup: error: $*" >&2; exit 1; }

# --- the machine: interpreter, headers, build tools -------------------------------------
PY="${PYTHON:-}"
if [[ -z "$PY" ]]; then
  for cand in python3.11 python3.12 python3.10; do
    if command -v "$cand" >/dev/null 2>&1; then PY="$(command -v "$cand")"; break; fi
  done
fi
[[ -n "$PY" ]] || die "no python3.11, python3.12 or python3.10 on PATH; install one (e.g. 'apt-get install python3.11 python3.11-venv python3.11-dev' or pyenv) or set PYTHON=/path/to/python3.11"
command -v "$PY" >/dev/null 2>&1 || [[ -x "$PY" ]] || die "PYTHON=$PY is not an executable"
ver="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
case "$ver" in
  3.10|3.11) ;;
  3.12) echo "setup: Python 3.12: pybullet has no wheel for it and compiles from source (measured 4-10 min on 2 cores)";;
  *) die "$PY is Python $ver; the ROS 2 Jazzy wheels and pybullet need Python 3.10, 3.11 or 3.12 (set PYTHON=/path/to/python3.11)";;
esac
"$PY" -c 'import venv, ensurepip' 2>/dev/null || die "$PY lacks the venv/ensurepip modules; install python$ver-venv"
pyh="$("$PY" -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["include"], "Python.h"))')"
[[ -f "$pyh" ]] || die "Python.h not found at $pyh (needed to build msgs_spec's Python bindings); install python$ver-dev"
command -v cmake >/dev/null 2>&1 || die "cmake not found (needed to build msgs_spec); install it with 'apt-get install cmake'"
command -v make >/dev/null 2>&1 || die "make not found; install it with 'apt-get install make'"
command -v cc >/dev/null 2>&1 || die "no C compiler (cc) found; install one with 'apt-get install build-essential'"
command -v c++ >/dev/null 2>&1 || die "no C++ compiler (c++) found; install one with 'apt-get install build-essential'"

hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }

# --- the venv and the distribution --------------------------------------------------------
if [[ ! -x "$VENV/bin/python" ]]; then
  echo "setup: creating $VENV with $PY (Python $ver)"
  "$PY" -m venv "$VENV"
fi
vver="$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "$vver" == "$ver" ]] || die "$VENV holds Python $vver but $PY is $ver; remove $VENV (make clean-venv) and rerun"

pip_hash="$(hash_of "$ROOT/pyproject.toml")"
if [[ "$(cat "$VENV/.stamp-pip" 2>/dev/null)" != "$pip_hash" ]]; then
  echo "setup: installing the distribution and its pinned dependencies (pip)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -e "$ROOT[build,test,bench,cluster,optimisers,colcon,live]"
  echo "$pip_hash" > "$VENV/.stamp-pip"
  rm -f "$VENV/.stamp-msgs"   # new wheels may have brought unrepaired CMake files
else
  echo "setup: Python distribution up to date"
fi
# ros2 run entries, package manifests, launch files: cheap, so always (they follow the sources).
"$VENV/bin/python" "$ROOT/tools/install_ament_entries.py"

# --- msgs_spec: ament_cmake + rosidl, installed into the venv prefix ------------------------
msgs_hash="$(cd "$ROOT" && hash_of msgs_spec/CMakeLists.txt msgs_spec/package.xml msgs_spec/msg/* msgs_spec/srv/* msgs_spec/action/*)"
if [[ "$(cat "$VENV/.stamp-msgs" 2>/dev/null)" != "$msgs_hash" ]]; then
  echo "setup: building msgs_spec (ament_cmake/rosidl) into $VENV"
  "$VENV/bin/python" "$ROOT/tools/fix_wheel_cmake.py"
  BUILD="$ROOT/build/msgs_spec"
  rm -rf "$BUILD"
  log="$ROOT/build/msgs_spec.log"
  mkdir -p "$BUILD"
  if ! ( PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" \
         cmake -S "$ROOT/msgs_spec" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release \
           -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
           -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
         && PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" cmake --build "$BUILD" -j "$(nproc)" \
         && cmake --install "$BUILD" ) > "$log" 2>&1; then
    tail -n 25 "$log" >&2
    die "building msgs_spec failed; the full log is $log"
  fi
  AMENT_PREFIX_PATH="$VENV" "$VENV/bin/python" -c 'import msgs_spec.msg, msgs_spec.srv, msgs_spec.action' \
    || die "msgs_spec built but does not import; see $log"
  echo "$msgs_hash" > "$VENV/.stamp-msgs"
else
  echo "setup: msgs_spec up to date"
fi

echo "setup: done in $(( $(date +%s) - start )) s (environment: $VENV)"
