"""Environment for DDS traffic kept on this machine (tests, benchmarks, local demos).

No ROS import: this only builds environment dictionaries for child processes.
"""

from __future__ import annotations

import fcntl
import os
import random
import sys
import tempfile
from pathlib import Path

from sc_ros.pipeline.resources import package_file

SHM_PROFILE_NAME = "fastdds_localhost_shm.xml"


def shm_profile_path() -> Path:
    """config/fastdds_localhost_shm.xml from the checkout or the install tree's share/sc_ros."""
    path = package_file("config", SHM_PROFILE_NAME)
    if path is None:
        raise FileNotFoundError(f"config/{SHM_PROFILE_NAME} not found in the source tree or share/sc_ros")
    return path


DOMAIN_IDS = range(1, 201)
# Per lock folder: the domains this process has handed out, oldest first, with the open lock
# file that holds each.
_held_by_dir: dict[Path, dict[int, int]] = {}


def unique_domain_id(lock_dir: str | os.PathLike | None = None) -> int:
    """A ROS_DOMAIN_ID in 1..200 that no other process on this machine holds and that this
    process has not handed out before (until all are used; then its oldest is reused).

    Each id is held by an exclusive ``flock`` on ``<tmp>/sc_ros_dds_domains/<id>.lock``, kept
    open until the process exits (the kernel releases it then, also on a crash). A random pick
    alone let two test runs on one machine, or a test and a leftover process of an earlier one,
    meet on a domain now and then: a client then took another node's detections for its own."""
    d = Path(lock_dir) if lock_dir is not None else Path(tempfile.gettempdir()) / "sc_ros_dds_domains"
    d.mkdir(parents=True, exist_ok=True)
    _held = _held_by_dir.setdefault(d.resolve(), {})
    ids = [i for i in DOMAIN_IDS if i not in _held]
    random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little")).shuffle(ids)
    for i in ids:
        fd = os.open(d / f"{i}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)  # held by another process
            continue
        _held[i] = fd
        return i
    if not _held:
        raise RuntimeError(f"every ROS domain id {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} is held by "
                           f"another process (lock files in {d})")
    oldest = next(iter(_held))
    _held[oldest] = _held.pop(oldest)  # reuse this process's oldest id; it stays held
    return oldest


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
