"""DDS image latency between two processes: Fast DDS defaults vs config/fastdds_localhost_shm.xml.

Latency = subscriber receive time - stamp set just before publish (same clock), for a
1280x384 rgb8 Image at 10 Hz, reliable QoS. Median over the run.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

from bench.common import record, write_results
from sc_ros.node.ros_env import localhost_env

PEER = str(Path(__file__).resolve().parent.parent / "test" / "dds_peer.py")
COUNT = 60


def measure(shm_profile: bool) -> dict:
    env = localhost_env(shm_profile=shm_profile)
    sub = subprocess.Popen([sys.executable, PEER, "sub", "--count", str(COUNT), "--timeout", "60"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    pub = subprocess.Popen([sys.executable, PEER, "pub", "--count", str(COUNT), "--period", "0.1"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out, _ = sub.communicate(timeout=120)
    finally:
        pub.kill()
        pub.wait()
    res = json.loads(out.strip().splitlines()[-1])
    lat = sorted(res["latency_ms"][5:])  # skip the first few (discovery, first SHM mapping)
    return {"median": statistics.median(lat), "p95": lat[int(0.95 * (len(lat) - 1))],
            "received": res["received"], "sent": COUNT}


def main() -> None:
    default = measure(False)
    shm = measure(True)
    write_results("dds", [
        record("dds.image_latency_ms_default", default["median"], "ms", None, "lower", None,
               p95_ms=default["p95"], received=default["received"], sent=default["sent"], size="1280x384 rgb8"),
        record("dds.image_latency_ms_shm_profile", shm["median"], "ms", None, "lower",
               "dds.image_latency_ms_default", p95_ms=shm["p95"], received=shm["received"], sent=shm["sent"],
               ratio_vs_default=shm["median"] / default["median"], size="1280x384 rgb8"),
    ])


if __name__ == "__main__":
    main()
