"""``mhg-gateway --config FILE`` (or ``python -m gateway``): the gateway daemon.

There is no default config: a gateway flies real vehicles, so it must be told which (with
``mission.autostart`` false unless the config says true). ``--check-config FILE`` validates a
config and prints the resolved settings as JSON: exit 0, or 2 with the file, key and rule.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
from pathlib import Path

from gateway.config import ConfigError, describe, load_gateway_config


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, load the config, run the daemon (or only check the config)."""
    parser = argparse.ArgumentParser(prog="mhg-gateway", description=__doc__)
    parser.add_argument("--config", type=Path, help="the gateway.toml to fly (required)")
    parser.add_argument("--check-config", type=Path, metavar="FILE", help="validate FILE, print what it resolves to")
    parser.add_argument(
        "--log-dir", type=Path, help="write the flight log (flight.jsonl, rotated) and gateway.json here"
    )
    parser.add_argument("--log-level", help="override [service] log_level")
    parser.add_argument("--log-format", choices=("text", "json"), default="text", help="log lines as text or JSON")
    parser.add_argument(
        "--lockstep", metavar="NAME", help="run on vehicle_sim's lockstep sim clock as NAME (simulation only)"
    )
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    args = parser.parse_args(argv)
    path = args.check_config or args.config
    if path is None:
        parser.error("give --config FILE (what to fly; e.g. configs/gateway/demo.toml), or --check-config FILE")
    try:
        config = load_gateway_config(path)
    except ConfigError as err:
        print(f"mhg-gateway: bad config: {err}", file=sys.stderr)
        return 2
    if args.check_config:
        print(json.dumps(describe(config), indent=2))
        return 0
    from gateway.io.daemon import run  # noqa: PLC0415 - sockets and zenoh load only once the config is good
    from gateway.io.logs import setup_logging  # noqa: PLC0415
    from mhg_common import lockstep  # noqa: PLC0415

    setup_logging(args.log_level or config.service.log_level, args.log_format)
    return lockstep.run(run(config, args.log_dir, Path(config.file), pinned_log_level=args.log_level), args.lockstep)


if __name__ == "__main__":
    sys.exit(main())
