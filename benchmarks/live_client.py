"""A Foxglove-protocol client process for benchmarks/bench_live.py: connects to URL, subscribes to every channel,
counts the messages per topic until the server closes, prints them as one JSON line.

    python benchmarks/live_client.py ws://HOST:PORT
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_live_client import FoxgloveClient  # noqa: E402


def main() -> None:
    c = FoxgloveClient(sys.argv[1])
    c.subscribe()
    print("subscribed", flush=True)
    c.closed.wait()
    print(json.dumps({t: len(m) for t, m in c.messages.items()}), flush=True)


if __name__ == "__main__":
    main()
