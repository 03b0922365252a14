"""DDS domain ids for local runs (sc_ros/node/ros_env.py): never shared between processes on one
machine, never handed out twice by one process while unused ones remain."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from sc_ros.node.ros_env import DOMAIN_IDS, localhost_env, unique_domain_id


def test_domain_ids_held_by_another_process_are_never_handed_out(tmp_path):
    n = len(DOMAIN_IDS)
    # Another process takes all ids but three and keeps them until told to exit.
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from sc_ros.node.ros_env import unique_domain_id
            print(" ".join(str(unique_domain_id({str(tmp_path)!r})) for _ in range({n - 3})), flush=True)
            sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        taken = {int(v) for v in holder.stdout.readline().split()}
        assert len(taken) == n - 3  # one process never repeats an id while others are free
        mine = [unique_domain_id(tmp_path) for _ in range(5)]
        free = set(DOMAIN_IDS) - taken
        assert set(mine[:3]) == free  # the three free ones, each once
        assert mine[3:] == mine[:2]   # then this process reuses its own, oldest first
    finally:
        holder.communicate("")
    # The holder's locks went with it: its ids are free again.
    assert unique_domain_id(tmp_path) in taken


def test_localhost_env_confines_dds_to_this_machine():
    env = localhost_env(domain_id=7, base={"FASTDDS_DEFAULT_PROFILES_FILE": "/elsewhere.xml"})
    assert env["ROS_DOMAIN_ID"] == "7" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"].endswith("fastdds_localhost_shm.xml")
    assert int(localhost_env()["ROS_DOMAIN_ID"]) in DOMAIN_IDS
