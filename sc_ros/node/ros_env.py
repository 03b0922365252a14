"""Environment for DDS traffic kept on this machine (tests, benchmarks, local demos).

No ROS import: this only builds environment dictionaries for child processes.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

from sc_ros.pipeline.resources import package_file

SHM_PROFILE_NAME = "fastdds_localhost_shm.xml"


def shm_profile_path() -> Path:
    """config/fastdds_localhost_shm.xml from the checkout or the install tree's share/sc_ros."""
    path = package_file("config", SHM_PROFILE_NAME)
    if path is None:
        raise FileNotFoundError(f"config/{SHM_PROFILE_NAME} not found in the source tree or share/sc_ros")
    return path


def unique_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..200 that differs between concurrent runs with high probability."""
    return random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little")).randint(1, 200)


def localhost_env(domain_id: int | None = None, shm_profile: bool = True, base: dict | None = None) -> dict:
    """A copy of the environment with DDS confined to localhost on one domain.

    ``shm_profile`` selects config/fastdds_localhost_shm.xml (64 MiB shared memory);
    False leaves Fast DDS on its built-in transports.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(unique_domain_id() if domain_id is None else domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    if shm_profile:
        profile = str(shm_profile_path())
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = profile
    env["PYTHONUNBUFFERED"] = "1"
    return env
