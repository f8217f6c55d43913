"""``python -m tests.support.truth_publisher``: stands in for vehicle_sim's sim/truth (one vehicle).

Publishes the level circle of tests/support/truth.py at a fixed rate, stamped with its own
monotonic clock (like vehicle_sim's sim time in real-time mode), for --duration seconds.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from stack.launch import zenoh_client
from tests.support.truth import circle_truth, encode_truth


def main(argv: list[str] | None = None) -> int:
    """Publish until the duration ends or a signal arrives."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--vehicle", default="vehicle1")
    parser.add_argument("--rate", type=float, default=400.0)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = zenoh_client(args.connect)
    publisher = session.declare_publisher("sim/truth")
    start = time.monotonic()
    period = 1.0 / args.rate
    k = 0
    while not stop.is_set() and time.monotonic() - start < args.duration:
        publisher.put(encode_truth({args.vehicle: circle_truth(k, k * period)}))
        k += 1
        stop.wait(max(0.0, start + k * period - time.monotonic()))
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
