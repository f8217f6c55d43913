"""``mhg-vehicle-sim [--config FILE] [--autopilot px4|ardupilot]`` (or ``python -m vehicle_sim``):
simulated quadrotors that speak PX4 (the default) or ArduCopter, on PX4 SITL's ports.

With no arguments: one default vehicle (iris), offboard link on UDP 14580 sending to 14540,
GCS link 18570 -> 14550, truth on Zenoh in peer mode.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import logging
import sys
from pathlib import Path

from vehicle_sim.config import load_config
from vehicle_sim.errors import SimConfigError


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, load the config, run the simulator."""
    parser = argparse.ArgumentParser(prog="mhg-vehicle-sim", description=__doc__)
    parser.add_argument("--config", type=Path, help="vehicle_sim TOML config (default: built-in defaults)")
    parser.add_argument(
        "--autopilot", choices=("px4", "ardupilot"), help="the personality (default: the config's sim.autopilot, px4)"
    )
    parser.add_argument("--check-config", type=Path, metavar="FILE", help="validate FILE and exit (0, or 2)")
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument(
        "--lockstep-clock", metavar="NAMES",
        help="be the lockstep sim clock of these participants (comma-separated; docs/wire.md sim/clock)",
    )  # fmt: skip
    parser.add_argument("--lockstep-step", type=float, default=0.005, metavar="S", help="the lockstep step (s)")
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = load_config(args.check_config or args.config)
    except SimConfigError as err:
        print(f"vehicle_sim: bad config: {err}", file=sys.stderr)
        return 2
    if args.autopilot is not None and args.autopilot != config.settings.autopilot:
        if config.settings.params:
            print("vehicle_sim: --autopilot cannot change the personality of a config with [params]", file=sys.stderr)
            return 2
        config = dataclasses.replace(config, settings=dataclasses.replace(config.settings, autopilot=args.autopilot))
    if args.check_config:
        names = ", ".join(f"{v.name} (sysid {v.sysid})" for v in config.vehicles)
        print(f"vehicle_sim: {args.check_config} is valid: {names}")
        return 0
    from mhg_common import lockstep  # noqa: PLC0415 - sockets and zenoh load only once the config is good
    from vehicle_sim.io.runner import run  # noqa: PLC0415

    if args.lockstep_clock is None:
        return lockstep.run(run(config), None)
    participants = [n for n in args.lockstep_clock.split(",") if n]
    if not participants or not 0.0 < args.lockstep_step <= 0.1:
        parser.error("--lockstep-clock needs participant names and --lockstep-step in (0, 0.1] s")
    return lockstep.run(run(config, (participants, args.lockstep_step)), "vehicle_sim")


if __name__ == "__main__":
    sys.exit(main())
