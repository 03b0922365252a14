"""Real DDS between two processes, kept on localhost on a unique domain."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sc_ros.node.ros_env import localhost_env

PEER = str(Path(__file__).resolve().parent / "dds_peer.py")
UPSTREAM = "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018"


@pytest.mark.parametrize("shm_profile", [True, False], ids=["shm_profile", "default_transport"])
def test_image_and_detections_cross_processes(shm_profile):
    env = localhost_env(shm_profile=shm_profile)
    sub = subprocess.Popen([sys.executable, PEER, "sub", "--count", "5", "--timeout", "40"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, PEER, "pub", "--count", "5", "--period", "0.2"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = sub.communicate(timeout=60)
    finally:
        pub.kill()
        pub.wait()
    assert sub.returncode == 0, f"subscriber failed: {out}\n{err[-2000:]}"
    res = json.loads(out.strip().splitlines()[-1])
    assert res["received"] >= 5 and res["bad"] == [] and res["detections_ok"] >= 5
    # The hash announced on the wire is upstream's: other ROS tools interoperate.
    assert res["type_hashes"]["Detection3DArray"] == UPSTREAM
