"""mhg_common.zenoh_access: the secure keys come all together or not at all, and become Zenoh's own entries."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import pytest

from gateway.config import ConfigError, load_gateway_config
from mhg_common.zenoh_access import AccessError, ZenohAccess, access_from_table, zenoh_entries

TLS = ["tls/127.0.0.1:7447"]
FULL = {
    "root_ca_certificate": "ca.pem",
    "certificate": "me.pem",
    "private_key": "me-key.pem",
    "user": "me",
    "password_file": "me.password",
}


def _access(table: Mapping[str, object], endpoints: list[str] = TLS) -> ZenohAccess:
    return access_from_table(table, endpoints, lambda p: f"/abs/{p}", lambda p: "secret\n")


def test_the_full_profile_resolves_paths_and_reads_the_password() -> None:
    access = _access(FULL)
    assert access == ZenohAccess("/abs/ca.pem", "/abs/me.pem", "/abs/me-key.pem", "me", "secret")
    entries = dict(zenoh_entries("client", TLS, access=access))
    assert json.loads(entries["transport/link/tls/connect_certificate"]) == "/abs/me.pem"
    assert entries["transport/link/tls/enable_mtls"] == "true"
    assert json.loads(entries["transport/auth/usrpwd/password"]) == "secret"


def test_no_secure_key_is_the_plain_profile() -> None:
    assert _access({}, ["tcp/127.0.0.1:7447"]) == ZenohAccess()
    assert not ZenohAccess().enabled
    assert [k for k, _ in zenoh_entries("client", ["tcp/127.0.0.1:7447"])] == [
        "mode",
        "scouting/multicast/enabled",
        "connect/endpoints",
    ]


@pytest.mark.parametrize(
    ("drop", "endpoints", "missing"),
    [
        ("private_key", TLS, "private_key"),
        ("certificate", TLS, "certificate"),
        ("root_ca_certificate", TLS, "root_ca_certificate"),
        ("password_file", TLS, "password_file"),
        ("user", TLS, "user"),
        ("", ["tcp/127.0.0.1:7447"], "connect"),
    ],
)
def test_a_half_configured_profile_is_refused_with_the_missing_key(
    drop: str, endpoints: list[str], missing: str
) -> None:
    table = {k: v for k, v in FULL.items() if k != drop}
    with pytest.raises(AccessError) as err:
        _access(table, endpoints)
    assert err.value.key == missing


def test_the_gateway_refuses_a_missing_certificate_file_by_key(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(
        '[zenoh]\nconnect = ["tls/127.0.0.1:7447"]\nroot_ca_certificate = "nowhere/ca.pem"\n'
        'certificate = "me.pem"\nprivate_key = "me-key.pem"\n'
    )
    with pytest.raises(ConfigError, match="does not exist") as err:
        load_gateway_config(path)
    assert err.value.key == "zenoh.root_ca_certificate"
