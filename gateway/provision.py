"""``python -m gateway.provision --config gateway.toml``: give a vehicle the gateway's signing key.

Sends SETUP_SIGNING (gateway/provisioning.py) from the vehicle's configured port to the vehicle
that talks to it, once it has heard the vehicle disarmed, and reports whether the vehicle then
signs with the key. Refused unless the vehicle's config has a ``signing_key_file`` and says
``[mavlink] provisioning_link_trusted = true``: SETUP_SIGNING carries the key in the clear, so
only a USB or wired bench link may carry it, never a radio. Run it with the gateway daemon
stopped (it binds the same port). Exit 0 provisioned, 1 refused or failed, 2 unusable config.
"""

from __future__ import annotations

import argparse
import select
import socket
import sys
import time
from pathlib import Path

from gateway.config import ConfigError, load_gateway_config
from gateway.io.daemon import wall_clock_10us
from gateway.provisioning import Phase, SigningProvisioner


def main(argv: list[str] | None = None) -> int:
    """Provision one vehicle of a gateway config."""
    parser = argparse.ArgumentParser(prog="python -m gateway.provision", description=__doc__)
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--vehicle", help="which [[vehicles]] entry (default: the only one)")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle's heartbeat")
    args = parser.parse_args(argv)
    try:
        config = load_gateway_config(args.config)
    except ConfigError as err:
        print(f"gateway.provision: {err}", file=sys.stderr)
        return 2
    chosen = [v for v in config.vehicles if args.vehicle in (None, v.name)]
    if len(chosen) != 1:
        print(
            f"gateway.provision: name one vehicle with --vehicle: {[v.name for v in config.vehicles]}", file=sys.stderr
        )
        return 2
    vehicle = chosen[0]
    key = vehicle.settings.signing_key
    if key is None:
        print(f"gateway.provision: {vehicle.name} has no [mavlink] signing_key_file", file=sys.stderr)
        return 2
    if not vehicle.provisioning_link_trusted:
        print(
            f"gateway.provision: {vehicle.name}'s link is not marked trusted ([mavlink] provisioning_link_trusted): "
            "SETUP_SIGNING carries the key in the clear",
            file=sys.stderr,
        )
        return 2
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((config.bind_host, vehicle.local_port))
        start = time.monotonic()
        core = SigningProvisioner(
            key,
            vehicle.settings.target_sysid,
            start,
            wall_clock_10us(),
            timeout_s=args.timeout,
            own_sysid=vehicle.settings.own_sysid,
            own_compid=vehicle.settings.own_compid,
        )
        sender: tuple[str, int] | None = None
        while core.outcome is None:
            wait = max(0.0, min(core.get_timer() - time.monotonic(), 0.2))
            if select.select([sock], [], [], wait)[0]:
                data, sender = sock.recvfrom(65535)
                core.receive_datagram(data, time.monotonic())
            core.handle_timer(time.monotonic())
            for frame in core.datagrams_to_send():
                if sender is not None:
                    sock.sendto(frame, sender)
    outcome = core.outcome
    print(f"gateway.provision: {vehicle.name}: {outcome.phase.value}: {outcome.reason}")
    return 0 if outcome.phase is Phase.PROVISIONED else 1


if __name__ == "__main__":
    sys.exit(main())
