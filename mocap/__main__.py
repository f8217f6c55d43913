"""``mhg-mocap`` (or ``python -m mocap``): publish poses from the configured source (default: the simulated one)."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import importlib.resources
import logging
import sys
from pathlib import Path

from mocap.config import SOURCE_KINDS, load_config
from mocap.errors import MocapConfigError

DEFAULT_CONFIG = Path(str(importlib.resources.files("mhg_configs"))) / "mocap" / "sim.toml"


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, load the config, run the daemon."""
    parser = argparse.ArgumentParser(prog="mhg-mocap", description=__doc__)
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="mocap TOML config")
    parser.add_argument("--check-config", type=Path, metavar="FILE", help="validate FILE and exit (0, or 2)")
    parser.add_argument("--source", choices=SOURCE_KINDS, help="override [source].kind")
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument(
        "--lockstep", metavar="NAME", help="run on vehicle_sim's lockstep sim clock as NAME (docs/wire.md sim/clock)"
    )
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = load_config(args.check_config or args.config)
    except MocapConfigError as err:
        print(f"mocap: bad config: {err}", file=sys.stderr)
        return 2
    if args.check_config:
        print(f"mocap: {args.check_config} is valid: source {config.source}, {len(config.bodies)} bodies")
        return 0
    if args.source:
        config = dataclasses.replace(config, source=args.source)
    from mhg_common import lockstep  # noqa: PLC0415 - zenoh loads only once the config is good
    from mocap.io.daemon import run  # noqa: PLC0415

    return lockstep.run(run(config), args.lockstep)


if __name__ == "__main__":
    sys.exit(main())
