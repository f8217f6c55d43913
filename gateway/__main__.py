"""``mhg-gateway --config FILE`` (or ``python -m gateway``): the gateway daemon.

There is no default config: a gateway flies real vehicles, so it must be told which (with
``mission.autostart`` false unless the config says true). ``--check-config FILE`` validates a
config and prints the resolved settings as JSON: exit 0, or 2 with the file, key and rule.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata
import json
import logging
import sys
from pathlib import Path
from typing import Any

from gateway.config import ConfigError, GatewayProcessConfig, load_gateway_config


def resolved(config: GatewayProcessConfig) -> dict[str, Any]:
    """The settings a config resolves to, for people (``--check-config``)."""
    return {
        "file": config.file,
        "vehicles": [
            {
                "name": v.name,
                "sysid": v.settings.target_sysid,
                "udp": f"{config.bind_host}:{v.local_port}",
                "pose_key": v.pose_key,
                "preset": v.settings.vehicle.name,
                "controller": v.settings.controller,
                "rate_hz": v.settings.tuning.rate_hz,
                "signing": v.settings.signing_key is not None,
                "geofence_ned_m": [
                    v.settings.safety.geofence_min_ned_m.tolist(),
                    v.settings.safety.geofence_max_ned_m.tolist(),
                ],
            }
            for v in config.vehicles
        ],
        "zenoh": {
            "mode": config.zenoh.mode,
            "connect": list(config.zenoh.connect),
            "tls": config.zenoh.access.root_ca_certificate is not None,
            "user": config.zenoh.access.user,
        },
        "autostart": config.autostart,
        "exit_when_landed": config.exit_when_landed,
        "status_hz": config.status_hz,
    }


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, load the config, run the daemon (or only check the config)."""
    parser = argparse.ArgumentParser(prog="mhg-gateway", description=__doc__)
    parser.add_argument("--config", type=Path, help="the gateway.toml to fly (required)")
    parser.add_argument("--check-config", type=Path, metavar="FILE", help="validate FILE, print what it resolves to")
    parser.add_argument(
        "--log-dir", type=Path, help="write the flight log (flight.jsonl, rotated) and gateway.json here"
    )
    parser.add_argument("--log-level", default="INFO")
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
        print(json.dumps(resolved(config), indent=2))
        return 0
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from gateway.io.daemon import run  # noqa: PLC0415 - sockets and zenoh load only once the config is good

    return asyncio.run(run(config, args.log_dir))


if __name__ == "__main__":
    sys.exit(main())
