"""Shared test setup.

The ROS wheels put every package's share/ under the venv prefix but set no
AMENT_PREFIX_PATH; a system ROS install sets it. Tests use the venv's when unset.
"""

import os
import sys

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# ``backend: auto`` picks the fastest installed engine (sc_ros.model.engines); tests that are not
# about engines keep the torch path they were written against. Engine tests name their backend.
os.environ.setdefault("SC_ROS_BACKEND", "torch")
