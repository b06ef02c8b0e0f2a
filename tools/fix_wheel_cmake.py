"""Point the ros-jazzy wheels' exported CMake targets at this interpreter's include dirs.

The *__rosidl_generator_pyExport.cmake files shipped by the message wheels (std_msgs,
geometry_msgs, ...) name the wheel build machine's paths
    /opt/python/cp311-cp311/include/python3.11
    /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include
in INTERFACE_INCLUDE_DIRECTORIES. CMake refuses to generate a project that links those targets
while the paths don't exist. This rewrites them, in the venv's own files only, to the running
Python's include dir and numpy's include dir. Idempotent: files without the paths are untouched.

Usage: <venv>/bin/python tools/fix_wheel_cmake.py [<prefix>]   (default: sys.prefix)
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

BUILD_PREFIX = '/opt/python/cp311-cp311'
PY_INCLUDE = BUILD_PREFIX + '/include/python3.11'
NUMPY_INCLUDE = BUILD_PREFIX + '/lib/python3.11/site-packages/numpy/_core/include'


def real_paths() -> dict[str, str]:
    import numpy

    py_include = sysconfig.get_paths()['include']
    np_include = numpy.get_include()
    for p in (py_include, np_include):
        if not Path(p, 'Python.h' if p == py_include else 'numpy/arrayobject.h').is_file():
            raise SystemExit(f'fix_wheel_cmake: expected headers missing under {p}')
    # Longest first, so the numpy path is not half-rewritten by a prefix match.
    return {NUMPY_INCLUDE: np_include, PY_INCLUDE: py_include}


def main(argv: list[str]) -> int:
    prefix = Path(argv[1] if len(argv) > 1 else sys.prefix).resolve()
    share = prefix / 'share'
    if not share.is_dir():
        raise SystemExit(f'fix_wheel_cmake: no {share}')
    mapping = real_paths()
    changed = 0
    for f in sorted(share.glob('*/cmake/*.cmake')):
        text = f.read_text()
        if BUILD_PREFIX not in text:
            continue
        new = text
        for old, repl in mapping.items():
            new = new.replace(old, repl)
        if BUILD_PREFIX in new:
            # An unexpected path under the wheel build prefix: leave it and say so.
            print(f'fix_wheel_cmake: warning: {f} still names {BUILD_PREFIX}', file=sys.stderr)
        if new != text:
            f.write_text(new)
            changed += 1
    print(f'fix_wheel_cmake: rewrote {changed} file(s) under {share}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
