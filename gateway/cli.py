"""``mhg-cli COMMAND`` (or ``python -m gateway.cli``): operate a running gateway over Zenoh.

Commands: arm, start (or takeoff), hold, resume, land, estop, goto X Y Z [--speed], trajectory
figure8|circle [--laps N] [--speed F] (sent to ``gateway/<vehicle>/cmd``, which the vehicle's
owner answers; with ``--gateway ID`` to that gateway's ``gateway/<vehicle>/cmd/<ID>``); claim and
release (a fleet shared by several gateways, docs/scale-out.md: ``claim --gateway ID`` makes a
standby take a vehicle nobody owns, ``release`` hands the owner's vehicle to a standby); status (the next
``gateway/<vehicle>/status``, for people, or ``--json``; ``--watch`` keeps printing); health
(exit 0 once the daemon publishes, i.e. it runs and has joined Zenoh; ``--vehicles`` also needs
every vehicle connected and none STOPPED: what compose healthchecks and systemd use).

Vehicles: ``--vehicle NAME`` (repeatable; default vehicle1), or every vehicle of ``--config
gateway.toml``, whose [zenoh] table is then used too. ``--zenoh-config FILE`` takes the secure
profile's credentials from another file's [zenoh] table (e.g. configs/secure/operator.toml).

Exit code: 0 accepted / status received / healthy; 1 refused (the reply says why) / unhealthy;
2 nothing answered or the settings are unusable.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

import zenoh

from gateway.autopilots import AUTOPILOTS, PX4
from gateway.commands import COMMAND_NAMES
from gateway.config import ConfigError, ZenohSettings, load_gateway_config, zenoh_settings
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


def describe_status(name: str, status: dict[str, Any]) -> str:
    """One vehicle's status for people: state and reason, mode, armed, mocap age, link quality."""
    mode = status.get("mode")
    profile = AUTOPILOTS.get(status.get("autopilot", "px4"), PX4)
    mode_name = status.get("mode_name") or (profile.mode_name(tuple(mode)) if mode else "-")
    tick = status.get("tick") or {}
    age = tick.get("mocap_age")
    link = status.get("link") or {}
    refused = sum(n for k, n in link.items() if k.startswith("signing_rejected"))
    parts = [
        f"{name}: {status.get('state', '?').upper()}",
        f"({status['reason']})" if status.get("reason") else "",
        f"mode {mode_name}",
        "armed" if status.get("armed") else "disarmed",
        "vehicle connected" if status.get("connected") else "vehicle NOT connected",
        f"mocap age {age * 1e3:.0f} ms" if isinstance(age, int | float) else "no mocap",
        f"setpoints sent {link.get('setpoints_sent', 0)}",
        f"bad frames {link.get('bad_frames', 0)}",
    ]
    if refused:
        parts.append(f"signing refusals {refused}")
    return "  ".join(p for p in parts if p)


def _statuses(session: zenoh.Session, names: list[str]) -> tuple[dict[str, dict[str, Any]], threading.Condition]:
    latest: dict[str, dict[str, Any]] = {}
    changed = threading.Condition()

    def keep(name: str) -> Any:
        def on_status(sample: zenoh.Sample) -> None:
            try:
                status = json.loads(sample.payload.to_bytes())
            except (json.JSONDecodeError, UnicodeDecodeError):
                return  # not a gateway's status: the CLI reports only what it can read
            with changed:
                latest[name] = status
                changed.notify_all()

        return on_status

    for name in names:
        session.declare_subscriber(f"gateway/{name}/status", keep(name))
    return latest, changed


def _status(session: zenoh.Session, names: list[str], args: argparse.Namespace) -> int:
    latest, changed = _statuses(session, names)
    deadline = time.monotonic() + args.timeout
    with changed:
        while len(latest) < len(names) and changed.wait(max(0.0, deadline - time.monotonic())):
            pass
        missing = [n for n in names if n not in latest]
        if missing:
            print(f"mhg-cli: no status from {', '.join(missing)} within {args.timeout:g} s", file=sys.stderr)
            return 2
        shown = dict(latest)
    _print(shown, args.json)
    while args.watch:
        time.sleep(args.watch_period)
        with changed:
            shown = dict(latest)
        _print(shown, args.json)
    return 0


def _print(statuses: dict[str, dict[str, Any]], as_json: bool) -> None:
    for name, status in statuses.items():
        print(json.dumps({"vehicle": name, **status}) if as_json else describe_status(name, status), flush=True)


def _health(session: zenoh.Session, names: list[str], args: argparse.Namespace) -> int:
    latest, changed = _statuses(session, names)
    deadline = time.monotonic() + args.timeout
    with changed:
        while time.monotonic() < deadline:
            if latest and (not args.vehicles or len(latest) == len(names)):
                break
            changed.wait(max(0.0, deadline - time.monotonic()))
        if not latest:
            print(f"mhg-cli health: no gateway publishes for {', '.join(names)}", file=sys.stderr)
            return 1
        if not args.vehicles:
            print("mhg-cli health: the gateway runs and has joined Zenoh")
            return 0
        problems = [f"{n}: no status" for n in names if n not in latest]
        for name, status in latest.items():
            if not status.get("connected"):
                problems.append(f"{name}: vehicle not connected")
            if status.get("state") == "stopped":
                problems.append(f"{name}: STOPPED ({status.get('reason', '')})")
    if problems:
        print("mhg-cli health: " + "; ".join(problems), file=sys.stderr)
        return 1
    print(f"mhg-cli health: {len(names)} vehicle(s) connected, none stopped")
    return 0


def _command(session: zenoh.Session, name: str, args: argparse.Namespace) -> int:
    request: dict[str, object] = {"command": args.command}
    if args.command == "goto":
        if len(args.args) != 3:
            print("mhg-cli: goto needs x y z (NED metres)", file=sys.stderr)
            return 2
        request.update(position_ned_m=[float(v) for v in args.args], speed_m_s=args.speed or 0.5)
    elif args.command == "trajectory":
        request.update(name=args.args[0] if args.args else "figure8", laps=args.laps, speed=args.speed or 1.0)
    key = f"gateway/{name}/cmd" if args.gateway is None else f"gateway/{name}/cmd/{args.gateway}"
    for reply in session.get(key, payload=json.dumps(request), timeout=args.timeout):
        if reply.ok is not None:
            answer = json.loads(reply.ok.payload.to_bytes())
            print(json.dumps(answer))
            return 0 if "accepted" in answer else 1  # refused: the reply says why
    print(f"mhg-cli: no gateway answered on {key}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Send one command, print status, or check health."""
    parser = argparse.ArgumentParser(prog="mhg-cli", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    parser.add_argument("command", choices=(*COMMAND_NAMES, "status", "health"))
    parser.add_argument("args", nargs="*", help="goto: x y z (NED, m); trajectory: figure8 | circle")
    parser.add_argument("--speed", type=float, help="goto: average m/s (0.5); trajectory: speed factor (1)")
    parser.add_argument("--laps", type=int, default=1, help="trajectory laps")
    parser.add_argument("--vehicle", action="append", help="a vehicle's name (repeatable; default vehicle1)")
    parser.add_argument("--config", type=Path, help="a gateway.toml: its vehicles and its [zenoh] table")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="a Zenoh router endpoint")
    parser.add_argument("--zenoh-config", type=Path, help="a TOML file whose [zenoh] table has the credentials")
    parser.add_argument("--gateway", help="send the command to this gateway id (a standby), not to the owner")
    parser.add_argument("--timeout", type=float, default=3.0)
    parser.add_argument("--json", action="store_true", help="status: JSON lines instead of text")
    parser.add_argument("--watch", action="store_true", help="status: keep printing")
    parser.add_argument("--watch-period", type=float, default=1.0, help="status --watch: seconds between prints")
    parser.add_argument("--vehicles", action="store_true", help="health: also every vehicle connected, none STOPPED")
    args = parser.parse_args(argv)
    try:
        names, settings = _target(args)
    except ConfigError as err:
        print(f"mhg-cli: {err}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(zenoh_config(settings))
    except zenoh.ZError as err:
        print(f"mhg-cli: cannot reach Zenoh at {list(settings.connect)}: {err}", file=sys.stderr)
        return 2 if args.command != "health" else 1
    try:
        if args.command == "status":
            return _status(session, names, args)
        if args.command == "health":
            return _health(session, names, args)
        if len(names) != 1:
            print("mhg-cli: a command goes to one vehicle: give --vehicle NAME", file=sys.stderr)
            return 2
        return _command(session, names[0], args)
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def _target(args: argparse.Namespace) -> tuple[list[str], ZenohSettings]:
    """The vehicles to address and the Zenoh settings to use."""
    settings = ZenohSettings("client", (args.connect,))
    names = list(args.vehicle or [])
    if args.config is not None:
        config = load_gateway_config(args.config)
        settings = config.zenoh
        names = names or [v.name for v in config.vehicles]
    if args.zenoh_config is not None:
        settings = zenoh_settings(str(args.zenoh_config), _table(args.zenoh_config))
    return names or ["vehicle1"], settings


if __name__ == "__main__":
    sys.exit(main())
