"""``python -m netfault`` (``mhg-netfault``): run the impairment proxy until SIGTERM or SIGINT.

Prints one JSON line once bound, {"listen_port": ..., "control_port": ...}, so a caller that
asked for port 0 learns the ports. Loopback by default. With ``--lockstep NAME --zenoh ENDPOINT``
it runs on vehicle_sim's lockstep sim clock (docs/wire.md sim/clock): delays, jitter and
blackouts are then sim seconds."""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata
import json
import signal
import sys

import zenoh

from mhg_common import lockstep
from mhg_common.zenoh_access import zenoh_entries
from netfault.impairment import Impairment
from netfault.proxy import Proxy


def _impairment(text: str) -> Impairment:
    try:
        table = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not JSON: {err}") from None
    if not isinstance(table, dict):
        raise argparse.ArgumentTypeError("an impairment is a JSON object, e.g. '{\"loss\": 0.2}'")
    try:
        return Impairment.from_mapping(table)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mhg-netfault", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    parser.add_argument("--host", default="127.0.0.1", help="address of every socket (default loopback)")
    parser.add_argument("--listen", type=int, default=0, help="port the vehicle sends to (0: any free)")
    parser.add_argument("--gateway", type=int, required=True, help="the gateway's MAVLink port")
    parser.add_argument("--control", type=int, default=0, help="JSON control port (0: any free)")
    parser.add_argument("--seed", type=int, default=0)
    empty = Impairment()
    parser.add_argument("--uplink", type=_impairment, default=empty, help="gateway to vehicle, JSON")
    parser.add_argument("--downlink", type=_impairment, default=empty, help="vehicle to gateway, JSON")
    parser.add_argument("--lockstep", metavar="NAME", help="run on vehicle_sim's lockstep sim clock as NAME")
    parser.add_argument("--zenoh", metavar="ENDPOINT", help="the Zenoh router the lockstep clock is on")
    return parser


async def _run(args: argparse.Namespace) -> None:
    proxy = Proxy((args.host, args.gateway), args.uplink, args.downlink, args.seed)
    listen, control = await proxy.open((args.host, args.listen), (args.host, args.control))
    member = None
    if args.lockstep is not None:
        config = zenoh.Config()
        for key, value in zenoh_entries("client", [args.zenoh]):
            config.insert_json5(key, value)
        session = zenoh.open(config)
        member = lockstep.join(session)
    print(json.dumps({"listen_port": listen, "control_port": control}), flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    proxy.close()
    if member is not None:
        member.close()
        session.close()
    print(json.dumps({"counts": {n: dict(d.counts) for n, d in proxy.directions.items()}}), flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.lockstep is not None and args.zenoh is None:
        parser.error("--lockstep needs --zenoh ENDPOINT (the router the clock is on)")
    try:
        lockstep.run(_run(args), args.lockstep)
    except (OSError, zenoh.ZError) as err:
        print(f"mhg-netfault: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
