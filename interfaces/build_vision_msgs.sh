#!/usr/bin/env bash
# Build interfaces/vision_msgs into a Python venv with plain CMake, for machines
# whose ROS 2 comes from PyPI wheels (no vision_msgs wheel exists).
# Usage: interfaces/build_vision_msgs.sh VENV
set -euo pipefail
venv=$(cd "$1" && pwd)
here=$(cd "$(dirname "$0")" && pwd)
py="$venv/bin/python"

if "$py" -c "import vision_msgs.msg" 2>/dev/null; then
  echo "vision_msgs already importable; nothing to build"
  exit 0
fi
"$venv/bin/pip" install -q -r "$here/requirements-build.txt"

# The wheels' generator_py export files hard-code the include directories of the
# machine that built them; point them at this venv's Python and numpy headers.
py_inc=$("$py" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
np_inc=$("$py" -c "import numpy; print(numpy.get_include())")
for f in "$venv"/share/*/cmake/export_*__rosidl_generator_pyExport.cmake; do
  sed -i -E "s#INTERFACE_INCLUDE_DIRECTORIES \"[^\"]*\"#INTERFACE_INCLUDE_DIRECTORIES \"${py_inc};${np_inc}\"#" "$f"
done

build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export PYTHONPATH="$venv/lib/python3.11/site-packages${PYTHONPATH:+:$PYTHONPATH}"
cmake -S "$here/vision_msgs" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" \
  -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
  -DPython3_EXECUTABLE="$py" -DPYTHON_EXECUTABLE="$py" >"$build/configure.log" 2>&1 \
  || { tail -40 "$build/configure.log"; exit 1; }
cmake --build "$build" -j"$(nproc)" >"$build/build.log" 2>&1 || { tail -40 "$build/build.log"; exit 1; }
cmake --install "$build" >/dev/null
"$py" -c "import vision_msgs.msg; print('vision_msgs built into', '$venv')"
