"""``make demo``: process the bundled demo recording with the shipped model."""

from __future__ import annotations

import sys


def main() -> int:
    print("make demo: the demo is not built yet (it needs the bag tools, the demo recording in bags/ "
          "and a trained model in models/; see the open issues).", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
