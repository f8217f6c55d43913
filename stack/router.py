"""``python -m stack.router``: a Zenoh router from zenoh-python (no zenohd binary exists here).

Listens on the given endpoints with multicast scouting off, and runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading

import zenoh

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def main(argv: list[str] | None = None) -> int:
    """Open a router session and hold it until signalled."""
    parser = argparse.ArgumentParser(prog="python -m stack.router", description=__doc__)
    parser.add_argument("--listen", action="append", help=f"endpoint to listen on (default {DEFAULT_LISTEN})")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    endpoints = args.listen or [DEFAULT_LISTEN]
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(endpoints))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        print(f"stack.router: cannot listen on {endpoints}: {err}", file=sys.stderr)
        return 2
    logging.getLogger("stack.router").info("zenoh router listening on %s", ", ".join(endpoints))
    stop.wait()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
