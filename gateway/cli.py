"""``mhg-cli COMMAND`` (or ``python -m gateway.cli``): operate a running gateway over Zenoh.

Commands: arm, start (or takeoff), hold, resume, land, estop, goto X Y Z [--speed], trajectory
figure8|circle [--laps N] [--speed F] (sent to ``gateway/<vehicle>/cmd``), and status
(prints the next sample of ``gateway/<vehicle>/status``). Exit code 0 on an accepted command or
a status received, 1 when the gateway refused it (the reply says why), 2 when nothing answered
or the Zenoh settings are unusable. ``--zenoh-config`` takes the secure profile's credentials.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
import threading
import tomllib
from pathlib import Path
from typing import Any

import zenoh

from gateway.commands import COMMAND_NAMES
from gateway.config import ConfigError, ZenohSettings, zenoh_settings
from gateway.io.zenoh_config import zenoh_config


def _table(path: Path) -> dict[str, Any]:
    """The [zenoh] table of a TOML file ({} if absent); ConfigError if it cannot be read."""
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(str(path), "", f"cannot be read as TOML: {err}") from None
    table = doc.get("zenoh", {})
    if not isinstance(table, dict):
        raise ConfigError(str(path), "zenoh", "must be a table")
    return table


def main(argv: list[str] | None = None) -> int:
    """Send one command or print one status."""
    parser = argparse.ArgumentParser(prog="mhg-cli", description=__doc__)
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    parser.add_argument("command", choices=(*COMMAND_NAMES, "status"))
    parser.add_argument("args", nargs="*", help="goto: x y z (NED, m); trajectory: figure8 | circle")
    parser.add_argument("--speed", type=float, help="goto: average m/s (0.5); trajectory: speed factor (1)")
    parser.add_argument("--laps", type=int, default=1, help="trajectory laps")
    parser.add_argument("--vehicle", default="vehicle1")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="a Zenoh router endpoint")
    parser.add_argument(
        "--zenoh-config",
        type=Path,
        help="a TOML file whose [zenoh] table (endpoints, certificates, user) is used instead of --connect, "
        "e.g. configs/secure/operator.toml",
    )
    parser.add_argument("--timeout", type=float, default=3.0)
    args = parser.parse_args(argv)
    try:
        settings = (
            zenoh_settings(str(args.zenoh_config), _table(args.zenoh_config))
            if args.zenoh_config
            else ZenohSettings("client", (args.connect,))
        )
    except ConfigError as err:
        print(f"gateway.cli: {err}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(zenoh_config(settings))
    except zenoh.ZError as err:
        print(f"gateway.cli: cannot reach Zenoh at {list(settings.connect)}: {err}", file=sys.stderr)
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
                return 0 if "accepted" in answer else 1  # refused: the reply says why
        print(f"gateway.cli: no gateway for {args.vehicle} answered", file=sys.stderr)
        return 2
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
