"""Find the executables the tests start as a user's shell (or ``ros2 run``) would.

The same suite runs inside the project venv (``.venv/bin/...``, PATH not necessarily set) and
under ``colcon test`` in a workspace, where the package's executables live in
``<prefix>/lib/sc_ros/`` of the install tree and are found through ``AMENT_PREFIX_PATH``.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Mapping
from pathlib import Path

PACKAGE = "sc_ros"


def find_executable(name: str, env: Mapping[str, str] | None = None) -> str:
    """Path of ``name``: ``<prefix>/lib/sc_ros/<name>`` for the first ament prefix that has it
    (where ``ros2 run sc_ros <name>`` looks), else ``PATH``, else beside the running interpreter
    (an unactivated venv). ``env``: the environment the program will run in (default: this
    process's). Raises FileNotFoundError listing where it looked."""
    env = os.environ if env is None else env
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        exe = Path(prefix) / "lib" / PACKAGE / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    found = shutil.which(name, path=env.get("PATH", os.defpath))
    if found:
        return found
    exe = Path(sys.executable).parent / name
    if exe.is_file() and os.access(exe, os.X_OK):
        return str(exe)
    raise FileNotFoundError(f"{name}: not found in <prefix>/lib/{PACKAGE} of AMENT_PREFIX_PATH ({', '.join(prefixes)}),"
                            f" on PATH, or beside {sys.executable}")
