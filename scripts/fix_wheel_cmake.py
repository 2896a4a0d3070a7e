#!/usr/bin/env python3
"""Point the ros-jazzy wheels' CMake exports at this interpreter's include dirs.

The wheels were built in a manylinux container, so their ``*Export.cmake`` files name
``/opt/python/cp311-cp311/include/python3.11`` and that container's numpy include dir. A
message package that links the Python type support then fails to configure. This rewrites
those paths in ``$VENV/share/**/cmake`` to the real ones. Idempotent: a second run finds
nothing to change and prints ``0 files changed``.

Usage: fix_wheel_cmake.py VENV_PREFIX
"""
import pathlib
import re
import sys
import sysconfig

import numpy

BUILD_PYTHON_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+/include/python3\.\d+')
BUILD_NUMPY_INCLUDE = re.compile(
    r'/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/_?core/include')


def main(argv):
    if len(argv) != 2:
        sys.stderr.write(__doc__)
        return 2
    share = pathlib.Path(argv[1]) / 'share'
    if not share.is_dir():
        sys.stderr.write(f'fix_wheel_cmake: {share} is not a directory\n')
        return 2
    py_inc = sysconfig.get_paths()['include']
    np_inc = numpy.get_include()
    changed = 0
    for path in share.glob('**/cmake/*.cmake'):
        text = path.read_text()
        new = BUILD_NUMPY_INCLUDE.sub(np_inc, text)
        new = BUILD_PYTHON_INCLUDE.sub(py_inc, new)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f'fix_wheel_cmake: {changed} files changed (python {py_inc}, numpy {np_inc})')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
