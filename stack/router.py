"""``mhg-router`` (or ``python -m stack.router``): a Zenoh router from zenoh-python (no zenohd binary exists here).

Plain (the local stack): listens on ``--listen`` endpoints (default tcp/127.0.0.1:7447), multicast
scouting off. Secure (docs/security.md): ``--config FILE.json5`` takes a whole Zenoh router config
in Zenoh's own format — TLS, the user/password dictionary and the ACL (configs/secure/router.json5)
— with its file paths taken relative to that file; ``--listen`` then overrides its endpoints.
A mesh of routers (docs/scale-out.md): ``--connect`` the other routers' endpoints (repeatable);
``--lease-s`` the lease this router announces (its clients drop it, and move to their next router,
after that long unheard; Zenoh's default is 10 s); in the secure profile ``--mesh-password-file``
(the ``router`` principal's password: the routers authenticate each other as clients do). Runs until SIGTERM or SIGINT.
Zenoh's own log (RUST_LOG, default ``warn``) reports refused
connections; ``--log-acl`` logs every ACL decision (Zenoh logs them at trace level: "... is
unauthorized to Put (ingress) on gateway/vehicle1/cmd"), which is verbose: one line a message.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import logging
import signal
import sys
import threading
from pathlib import Path

import zenoh

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
PATH_KEYS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
    "transport/auth/usrpwd/dictionary_file",
)
MESH_USER = "router"
"""The principal a secure router connects to the others of its mesh as (configs/secure/router.json5)."""
"""Config entries that name files: resolved against the config file's directory."""
ACL_LOG = "zenoh::net::routing::interceptor::access_control"


def router_config(
    config_file: Path | None,
    listen: list[str] | None,
    connect: list[str] | None = None,
    lease_s: float | None = None,
    mesh_password: str | None = None,
) -> zenoh.Config:
    """The router's zenoh.Config: from ``config_file`` (mode forced to router) or the plain defaults;
    ``connect`` and ``lease_s`` override the file's; ``mesh_password`` is the `router` principal's,
    presented to the routers it connects to."""
    if config_file is None:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps(listen or [DEFAULT_LISTEN]))
    else:
        config = zenoh.Config.from_file(str(config_file))
        for key in PATH_KEYS:
            value = json.loads(config.get_json(key))
            if isinstance(value, str) and not Path(value).is_absolute():
                config.insert_json5(key, json.dumps(str((config_file.parent / value).resolve())))
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("mode", json.dumps("router"))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    if lease_s is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(round(lease_s * 1000)))
    if mesh_password is not None:
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(MESH_USER))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(mesh_password))
    return config


def main(argv: list[str] | None = None) -> int:
    """Open a router session and hold it until signalled."""
    parser = argparse.ArgumentParser(prog="mhg-router", description=__doc__)
    parser.add_argument("--version", action="version", version=importlib.metadata.version("mpc-hil-gateway"))
    parser.add_argument("--listen", action="append", help=f"endpoint to listen on (default {DEFAULT_LISTEN})")
    parser.add_argument("--config", type=Path, help="a Zenoh router config (JSON5), e.g. configs/secure/router.json5")
    parser.add_argument("--connect", action="append", help="another router of the mesh (repeatable)")
    parser.add_argument("--lease-s", type=float, help="the transport lease this router announces, s")
    parser.add_argument(
        "--mesh-password-file", type=Path, help="secure mesh: the `router` principal's password (certs/router.password)"
    )
    parser.add_argument("--log-acl", action="store_true", help="log every ACL decision, denials included")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    zenoh.init_log_from_env_or(f"warn,{ACL_LOG}=trace" if args.log_acl else "warn")
    try:
        if args.lease_s is not None and not 0.1 <= args.lease_s <= 60.0:
            raise ValueError(f"--lease-s must lie in 0.1..60, got {args.lease_s}")
        password = None if args.mesh_password_file is None else args.mesh_password_file.read_text().strip()
        config = router_config(args.config, args.listen, args.connect, args.lease_s, password)
    except (zenoh.ZError, OSError, ValueError) as err:
        print(f"stack.router: cannot use {args.config or 'the command line'}: {err}", file=sys.stderr)
        return 2
    endpoints = json.loads(config.get_json("listen/endpoints"))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        print(f"stack.router: cannot listen on {endpoints}: {err}", file=sys.stderr)
        return 2
    logging.getLogger("stack.router").info("zenoh router listening on %s", endpoints)
    stop.wait()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
