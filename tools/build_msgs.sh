#!/usr/bin/env bash
# Build the cdpr_msgs interface package (msg_defs/) with CMake against the ros-jazzy-* wheels
# in a venv, and install it into that venv's prefix, so that `<venv>/bin/python -c
# "import cdpr_msgs.msg"` works with nothing sourced.
#
# Why the prefix: the wheels lay ROS out as a merged install space in the venv (lib/, share/,
# include/, lib/python3.11/site-packages). Their ros_wheels_bootstrapper .pth re-execs Python
# with <sys.prefix>/lib on LD_LIBRARY_PATH, so the generated lib*.so files installed to
# <venv>/lib are found at run time, and the Python package lands in site-packages.
#
# Usage: tools/build_msgs.sh [VENV] [BUILD_DIR]   (defaults: .venv, build/cdpr_msgs)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$(cd "${1:-$repo/.venv}" && pwd)"
build_dir="${2:-$repo/build/cdpr_msgs}"
py="$venv/bin/python"

[ -x "$py" ] || { echo "build_msgs: no python at $py" >&2; exit 1; }

# 1. The message wheels' exported CMake targets name their build machine's include dirs.
"$py" "$repo/tools/fix_wheel_cmake.py" "$venv"

# 2. Configure, build, install. The wheels are the only underlay; keep any sourced ROS out.
export AMENT_PREFIX_PATH="$venv"
export CMAKE_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
unset COLCON_PREFIX_PATH PYTHONPATH ROS_DISTRO || true

generator=()
if command -v ninja >/dev/null 2>&1; then generator=(-G Ninja); fi
# A build dir configured with another generator can't be reused.
if [ -f "$build_dir/CMakeCache.txt" ] && ! grep -q "CMAKE_HOME_DIRECTORY:INTERNAL=$repo/msg_defs\$" "$build_dir/CMakeCache.txt"; then
  rm -rf "$build_dir"
fi
if [ -f "$build_dir/CMakeCache.txt" ]; then
  want="${generator[1]:-Unix Makefiles}"
  grep -q "CMAKE_GENERATOR:INTERNAL=$want\$" "$build_dir/CMakeCache.txt" || rm -rf "$build_dir"
fi

mkdir -p "$build_dir"
cmake -S "$repo/msg_defs" -B "$build_dir" "${generator[@]}" \
  -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_INSTALL_PREFIX="$venv" \
  -DPython3_EXECUTABLE="$py" \
  -DBUILD_TESTING=OFF \
  -Wno-dev > "$build_dir/configure.log" 2>&1 || {
    cat "$build_dir/configure.log" >&2; echo "build_msgs: configure failed" >&2; exit 1; }
cmake --build "$build_dir" --parallel "$(nproc)"
cmake --install "$build_dir" > "$build_dir/install.log"

# 3. Smoke check with nothing sourced, from outside the repo.
(cd / && env -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH "$py" -c \
  "import rclpy, cdpr_msgs.msg as m; m.EndEffectorState(); m.CableForces(); m.TrajectorySetpoint()")
echo "build_msgs: cdpr_msgs installed into $venv"
