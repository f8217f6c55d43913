"""Zenoh session settings as Zenoh's own config entries, and the secure profile's keys, once. Pure.

Every process (gateway, mocap, vehicle_sim, the CLI, the router's clients in tests) turns its
``[zenoh]`` table into the same JSON5 entries: mode, endpoints, multicast scouting off unless
asked for, and, for the secure profile, Zenoh's own mechanisms: TLS with a client certificate
(``transport/link/tls``, mutual TLS) and user/password authentication (``transport/auth/usrpwd``).
The router's ACL (configs/secure/router.json5) then decides what each principal may do.

The secure keys come all together or not at all: a certificate without its private key, a
``tls/`` endpoint without a CA, or a user without a password file is refused with the missing
key, so a half-configured lab never falls back to an open session silently. File reads are the
caller's (``read_secret``); paths are resolved by the caller (``resolve``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

ACCESS_KEYS = ("root_ca_certificate", "certificate", "private_key", "user", "password_file")
"""The ``[zenoh]`` keys of the secure profile (docs/security.md)."""


class AccessError(ValueError):
    """A secure-profile key that is missing, misplaced or unreadable: ``key`` and ``rule``."""

    def __init__(self, key: str, rule: str) -> None:
        super().__init__(f"{key}: {rule}")
        self.key, self.rule = key, rule


@dataclass(frozen=True, slots=True)
class ZenohAccess:
    """TLS and user/password settings for one session (all None: the plain local profile)."""

    root_ca_certificate: str | None = None
    certificate: str | None = None
    private_key: str | None = None
    user: str | None = None
    password: str | None = None

    @property
    def enabled(self) -> bool:
        """Whether any protection is configured."""
        return self.root_ca_certificate is not None or self.user is not None


def access_from_table(
    table: Mapping[str, object],
    endpoints: Sequence[str],
    resolve: Callable[[str], str],
    read_secret: Callable[[str], str],
) -> ZenohAccess:
    """The secure keys of a ``[zenoh]`` table, checked for completeness; AccessError names the key."""
    values: dict[str, str] = {}
    for key in ACCESS_KEYS:
        if key in table:
            value = table[key]
            if not isinstance(value, str) or not value:
                raise AccessError(key, f"must be a non-empty string, got {value!r}")
            values[key] = value
    tls_endpoints = [e for e in endpoints if e.startswith(("tls/", "quic/"))]
    if ("certificate" in values) != ("private_key" in values):
        missing = "private_key" if "certificate" in values else "certificate"
        raise AccessError(missing, "a client certificate needs both certificate and private_key")
    if "certificate" in values and "root_ca_certificate" not in values:
        raise AccessError("root_ca_certificate", "a client certificate needs the CA that signed the router's")
    if tls_endpoints and "root_ca_certificate" not in values:
        raise AccessError("root_ca_certificate", f"endpoint {tls_endpoints[0]} is TLS: give the CA certificate")
    if "root_ca_certificate" in values and len(tls_endpoints) != len(endpoints):
        plain = next(e for e in endpoints if e not in tls_endpoints)
        raise AccessError("connect", f"{plain} is not TLS while TLS is configured: use a tls/ endpoint")
    if ("user" in values) != ("password_file" in values):
        missing = "password_file" if "user" in values else "user"
        raise AccessError(missing, "user/password authentication needs both user and password_file")
    password = None
    if "password_file" in values:
        password = read_secret(resolve(values["password_file"])).strip()
        if not password:
            raise AccessError("password_file", f"{values['password_file']} is empty")
    paths = {k: resolve(values[k]) for k in ("root_ca_certificate", "certificate", "private_key") if k in values}
    return ZenohAccess(
        paths.get("root_ca_certificate"),
        paths.get("certificate"),
        paths.get("private_key"),
        values.get("user"),
        password,
    )


def zenoh_entries(
    mode: str,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    multicast_scouting: bool = False,
    access: ZenohAccess | None = None,
    lease_s: float | None = None,
) -> list[tuple[str, str]]:
    """(config path, JSON value) pairs for ``zenoh.Config.insert_json5``. ``lease_s``: the transport
    lease this session announces (the peer drops it after that long unheard); None keeps Zenoh's."""
    entries = [("mode", json.dumps(mode)), ("scouting/multicast/enabled", json.dumps(multicast_scouting))]
    if lease_s is not None:
        entries.append(("transport/link/tx/lease", json.dumps(round(lease_s * 1000))))
    if connect:
        entries.append(("connect/endpoints", json.dumps(list(connect))))
    if listen:
        entries.append(("listen/endpoints", json.dumps(list(listen))))
    if access is not None and access.root_ca_certificate is not None:
        entries.append(("transport/link/tls/root_ca_certificate", json.dumps(access.root_ca_certificate)))
        if access.certificate is not None and access.private_key is not None:
            entries.append(("transport/link/tls/enable_mtls", "true"))
            entries.append(("transport/link/tls/connect_certificate", json.dumps(access.certificate)))
            entries.append(("transport/link/tls/connect_private_key", json.dumps(access.private_key)))
    if access is not None and access.user is not None and access.password is not None:
        entries.append(("transport/auth/usrpwd/user", json.dumps(access.user)))
        entries.append(("transport/auth/usrpwd/password", json.dumps(access.password)))
    return entries
