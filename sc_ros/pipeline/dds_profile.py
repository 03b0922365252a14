"""The Fast DDS profile sc_ros's own ROS processes apply when the user chose none.

No ROS import (it only sets environment variables before ``rclpy.init``), so the node and the
bag tools share it without the bag tools importing the node.
"""

from __future__ import annotations

import os
from pathlib import Path

DEFAULT_PROFILE = Path(__file__).resolve().parents[2] / "config" / "fastdds_shm.xml"
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def _shipped_profile() -> str | None:
    """config/fastdds_shm.xml of the source tree, else of the installed package's share dir."""
    if DEFAULT_PROFILE.is_file():
        return str(DEFAULT_PROFILE)
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("sc_ros")) / "config" / DEFAULT_PROFILE.name
    except Exception:  # no ament index (not installed with colcon)
        return None
    return str(p) if p.is_file() else None


def apply_default_dds_profile(env: dict | None = None) -> str | None:
    """Point Fast DDS at config/fastdds_shm.xml (64 MiB shared memory, UDP as usual) unless the
    user chose a profile, another RMW, or ``SC_ROS_DDS_PROFILE=none``; call before rclpy.init.

    Why: with Fast DDS's built-in transports a 1.5 MB image does not fit the 512 KiB shared
    memory segment, goes over fragmented UDP, and readers on the same host lose most frames
    (issue 20: 1-5 of 8). Both ends must use the profile; the node and ``sc-ros bag replay``
    apply it themselves so the documented commands work without an ``export``. Returns the
    profile applied, or None."""
    env = os.environ if env is None else env
    if env.get("SC_ROS_DDS_PROFILE", "").lower() == "none" or any(env.get(k) for k in PROFILE_VARS):
        return None
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return None
    profile = env.get("SC_ROS_DDS_PROFILE") or _shipped_profile()
    if not profile:
        return None
    for k in PROFILE_VARS:
        env[k] = profile
    return profile
