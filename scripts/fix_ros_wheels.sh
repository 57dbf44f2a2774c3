#!/usr/bin/env bash
# The ros-jazzy-* wheels ship *__rosidl_generator_pyExport.cmake files that name the Python and
# numpy include folders of the machine that built them (/opt/python/cp311-cp311/...). CMake then
# refuses every message package ("includes non-existent path"). Point them at this venv's.
set -euo pipefail
VENV=${1:?usage: fix_ros_wheels.sh VENV}
PY="$VENV/bin/python"
PYINC=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NPINC=$("$PY" -c 'import numpy; print(numpy.get_include())')
[ -f "$PYINC/Python.h" ] || { echo "fix_ros_wheels: no Python.h in $PYINC" >&2; exit 1; }
# (nothing to fix is fine: a venv set up before has been fixed already)
{ grep -rl '/opt/python/cp311-cp311' "$VENV/share" --include='*.cmake' 2>/dev/null || true; } | while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$PYINC#g" \
         -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NPINC#g" "$f"
done
if grep -rql '/opt/python/cp311-cp311' "$VENV/share" --include='*.cmake' 2>/dev/null; then
  echo "fix_ros_wheels: some cmake files still name /opt/python/cp311-cp311" >&2
  exit 1
fi
