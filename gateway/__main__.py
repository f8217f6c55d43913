"""``python -m gateway --config configs/gateway/demo.toml [--log-dir DIR]``: fly one vehicle."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from gateway.config import ConfigError, load_gateway_config

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "gateway" / "demo.toml"


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, load the config, run the daemon."""
    parser = argparse.ArgumentParser(prog="python -m gateway", description=__doc__)
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    parser.add_argument("--log-dir", type=Path, help="write flight.jsonl and gateway.json here on exit")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = load_gateway_config(args.config)
    except ConfigError as err:
        print(f"gateway: bad config: {err}", file=sys.stderr)
        return 2
    from gateway.io.daemon import run  # noqa: PLC0415 - sockets and zenoh load only once the config is good

    return asyncio.run(run(config, args.log_dir))


if __name__ == "__main__":
    sys.exit(main())
