"""Watch a node's /diagnostics from a fresh process (its own DDS participant and profile: Fast DDS
loads XML profiles once per process, so a test process that already joined with another profile
cannot observe a node on this environment's transports).

  python test/diag_probe.py --sets N --timeout S   (prints the last diagnostics values as JSON)

Waits until frames_out + frames_dropped_busy >= N (or the timeout), then one more second.
"""

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from node_harness import Client  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sets", type=int, required=True)
    p.add_argument("--timeout", type=float, default=60.0)
    args = p.parse_args()
    client = Client(dict(os.environ))
    try:
        def formed() -> int:
            d = client.last_diag_values()
            return int(d.get("frames_out", 0)) + int(d.get("frames_dropped_busy", 0))

        client.spin_until(lambda: formed() >= args.sets, args.timeout)
        client.spin(1.0)
        print(json.dumps({k: v for k, v in client.last_diag_values().items() if not k.startswith("_")}), flush=True)
    finally:
        client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
