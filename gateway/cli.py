"""``python -m gateway.cli COMMAND``: operate a running gateway over Zenoh.

Commands: arm, start (or takeoff), hold, resume, land, estop, goto X Y Z [--speed], trajectory
figure8|circle [--laps N] [--speed F] (sent to ``gateway/<vehicle>/cmd``), and status
(prints the next sample of ``gateway/<vehicle>/status``). Exit code 0 on an accepted command or
a status received, 1 when the gateway answered with an error, 2 when nothing answered.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import zenoh

from gateway.commands import COMMAND_NAMES
from gateway.io.zenoh_config import zenoh_config


def main(argv: list[str] | None = None) -> int:
    """Send one command or print one status."""
    parser = argparse.ArgumentParser(prog="python -m gateway.cli", description=__doc__)
    parser.add_argument("command", choices=(*COMMAND_NAMES, "status"))
    parser.add_argument("args", nargs="*", help="goto: x y z (NED, m); trajectory: figure8 | circle")
    parser.add_argument("--speed", type=float, help="goto: average m/s (0.5); trajectory: speed factor (1)")
    parser.add_argument("--laps", type=int, default=1, help="trajectory laps")
    parser.add_argument("--vehicle", default="vehicle1")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="a Zenoh router endpoint")
    parser.add_argument("--timeout", type=float, default=3.0)
    args = parser.parse_args(argv)
    try:
        session = zenoh.open(zenoh_config("client", [args.connect]))
    except zenoh.ZError as err:
        print(f"gateway.cli: cannot reach Zenoh at {args.connect}: {err}", file=sys.stderr)
        return 2
    try:
        if args.command == "status":
            got = threading.Event()
            text: list[str] = []

            def on_status(sample: zenoh.Sample) -> None:
                if not got.is_set():
                    text.append(sample.payload.to_bytes().decode())
                    got.set()

            session.declare_subscriber(f"gateway/{args.vehicle}/status", on_status)
            if not got.wait(args.timeout):
                print(f"gateway.cli: no status from {args.vehicle} within {args.timeout:g} s", file=sys.stderr)
                return 2
            print(json.dumps(json.loads(text[0]), indent=2))
            return 0
        request: dict[str, object] = {"command": args.command}
        if args.command == "goto":
            if len(args.args) != 3:
                print("gateway.cli: goto needs x y z (NED metres)", file=sys.stderr)
                return 2
            request.update(position_ned_m=[float(v) for v in args.args], speed_m_s=args.speed or 0.5)
        elif args.command == "trajectory":
            request.update(name=args.args[0] if args.args else "figure8", laps=args.laps, speed=args.speed or 1.0)
        for reply in session.get(f"gateway/{args.vehicle}/cmd", payload=json.dumps(request), timeout=args.timeout):
            if reply.ok is not None:
                answer = json.loads(reply.ok.payload.to_bytes())
                print(json.dumps(answer))
                return 0 if "accepted" in answer else 1
        print(f"gateway.cli: no gateway for {args.vehicle} answered", file=sys.stderr)
        return 2
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
