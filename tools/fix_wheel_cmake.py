"""Repair the ROS wheels' exported CMake files so that msgs_spec can build against them.

Why: some `share/*/cmake/*__rosidl_generator_pyExport.cmake` files shipped in the
ros-jazzy wheels name the wheel builder's interpreter include folder
(/opt/python/cp311-cp311/include/python3.11) and its numpy include folder. CMake rejects
imported targets whose include folders do not exist, so rosidl_generate_interfaces fails.
This rewrites those paths to this interpreter's include folder and numpy's. Idempotent:
a second run finds nothing to change.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy


def main() -> int:
    """Rewrite foreign include folders in the venv's exported CMake files; print the count."""
    prefix = Path(sys.prefix)
    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    # The builder's folders: ".../include/python3.X" and ".../site-packages/numpy/_core/include".
    py_pat = re.compile(r"/opt/python/[^;\"]*?/include/python3\.\d+")
    np_pat = re.compile(r"/opt/python/[^;\"]*?/site-packages/numpy/(?:_core|core)/include")
    changed = 0
    for path in sorted(prefix.glob("share/*/cmake/*.cmake")):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        new = np_pat.sub(np_inc, text)
        new = py_pat.sub(py_inc, new)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"fix_wheel_cmake: {changed} exported CMake file(s) repaired")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
