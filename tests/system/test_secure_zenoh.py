"""The secure Zenoh profile with real processes: the router (configs/secure/router.json5, a fresh
throwaway CA from stack.certs) refuses a client without credentials, and its ACL lets each
principal do only its part. A denial is observed as no delivery and no reply, and the router logs it."""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from mhg_common.zenoh_access import ZenohAccess
from stack.certs import make_certs
from stack.launch import ROOT, free_tcp_port, started, zenoh_client

WAIT_S = 1.0  # for a put or a declaration to cross the router on loopback


class _Profile:
    def __init__(self, directory: Path, endpoint: str) -> None:
        self.directory, self.endpoint = directory, endpoint

    def access(self, principal: str) -> ZenohAccess:
        c = self.directory / "certs"
        password = (c / f"{principal}.password").read_text().strip()
        return ZenohAccess(
            str(c / "ca.pem"), str(c / f"{principal}.pem"), str(c / f"{principal}-key.pem"), principal, password
        )

    def session(self, principal: str) -> zenoh.Session:
        return zenoh_client(self.endpoint, wait_s=10.0, access=self.access(principal))


@pytest.fixture(scope="module")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Profile]:
    directory = tmp_path_factory.mktemp("secure")
    shutil.copyfile(ROOT / "configs" / "secure" / "router.json5", directory / "router.json5")
    make_certs(directory / "certs")
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    args = ["-m", "stack.router", "--config", str(directory / "router.json5"), "--listen", endpoint, "--log-acl"]
    with started(args, directory / "router.log"):
        yield _Profile(directory, endpoint)


def _collect(session: zenoh.Session, key: str) -> list[bytes]:
    got: list[bytes] = []
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        with lock:
            got.append(sample.payload.to_bytes())

    session.declare_subscriber(key, keep)
    return got


def test_a_client_without_credentials_cannot_connect(profile: _Profile) -> None:
    base = profile.access("operator")
    attempts = {
        "plain TCP": ("tcp/" + profile.endpoint.split("/", 1)[1], None),
        "TLS, no client certificate": (
            profile.endpoint,
            ZenohAccess(base.root_ca_certificate, user=base.user, password=base.password),
        ),
        "TLS, wrong password": (
            profile.endpoint,
            ZenohAccess(base.root_ca_certificate, base.certificate, base.private_key, base.user, "guess"),
        ),
    }
    for what, (endpoint, access) in attempts.items():
        with pytest.raises(zenoh.ZError):
            zenoh_client(endpoint, access=access)
            pytest.fail(f"{what} connected")


def test_only_the_operator_may_command_and_a_viewer_gets_no_reply(profile: _Profile) -> None:
    gateway, operator, viewer = (profile.session(p) for p in ("gateway", "operator", "viewer"))
    try:
        asked: list[str] = []

        def answer(query: zenoh.Query) -> None:
            asked.append(str(query.key_expr))
            query.reply(query.key_expr, b'{"accepted": "hold"}')

        gateway.declare_queryable("gateway/vehicle1/cmd", answer)
        time.sleep(WAIT_S)
        viewer_replies = [
            r for r in viewer.get("gateway/vehicle1/cmd", payload=b'{"command": "estop"}', timeout=2.0) if r.ok
        ]
        assert viewer_replies == [] and asked == []  # the query never reached the gateway
        operator_replies = [
            r.ok.payload.to_bytes()
            for r in operator.get("gateway/vehicle1/cmd", payload=b'{"command": "hold"}', timeout=2.0)
            if r.ok
        ]
        assert operator_replies == [b'{"accepted": "hold"}'] and len(asked) == 1
    finally:
        for s in (gateway, operator, viewer):
            s.close()
    assert (
        "is unauthorized to Query (ingress) on gateway/vehicle1/cmd" in (profile.directory / "router.log").read_text()
    )


def test_poses_come_only_from_mocap_and_mocap_cannot_publish_gateway_keys(profile: _Profile) -> None:
    gateway, mocap, viewer, operator = (profile.session(p) for p in ("gateway", "mocap", "viewer", "operator"))
    try:
        poses = _collect(gateway, "mocap/vehicle1/pose")
        statuses = _collect(operator, "gateway/vehicle1/status")
        time.sleep(WAIT_S)
        viewer.put("mocap/vehicle1/pose", b"spoofed by the viewer")
        mocap.put("gateway/vehicle1/status", b"spoofed by mocap")
        mocap.put("mocap/vehicle1/pose", b"from mocap")
        gateway.put("gateway/vehicle1/status", b"from the gateway")
        time.sleep(WAIT_S)
        assert poses == [b"from mocap"]
        assert statuses == [b"from the gateway"]
    finally:
        for s in (gateway, mocap, viewer, operator):
            s.close()
    log = (profile.directory / "router.log").read_text()
    assert "is unauthorized to Put (ingress) on mocap/vehicle1/pose" in log
    assert "is unauthorized to Put (ingress) on gateway/vehicle1/status" in log


def test_gateways_see_each_others_ownership_tokens_and_the_operator_reaches_each_gateway(profile: _Profile) -> None:
    """What a fleet shared by several gateways needs of the ACL (docs/scale-out.md): a gateway's
    token reaches the other gateway's liveliness subscriber, before and after it subscribes, and
    the operator's command reaches one gateway by its own key."""
    owner, standby, operator = profile.session("gateway"), profile.session("gateway"), profile.session("operator")
    try:
        early = owner.liveliness().declare_token("gateway/vehicle1/alive/gw-a/1")
        time.sleep(WAIT_S)
        seen: list[str] = []
        standby.liveliness().declare_subscriber(
            "gateway/vehicle1/alive/**", lambda s: seen.append(f"{s.kind} {s.key_expr}"), history=True
        )
        standby.declare_queryable("gateway/vehicle1/cmd/gw-b", lambda q: q.reply(q.key_expr, b'{"refused": "hold"}'))
        time.sleep(WAIT_S)
        early.undeclare()
        time.sleep(WAIT_S)
        replies = [
            r.ok.payload.to_bytes()
            for r in operator.get("gateway/vehicle1/cmd/gw-b", payload=b'{"command": "hold"}', timeout=2.0)
            if r.ok
        ]
    finally:
        for session in (owner, standby, operator):
            session.close()
    assert seen == ["SampleKind.PUT gateway/vehicle1/alive/gw-a/1", "SampleKind.DELETE gateway/vehicle1/alive/gw-a/1"]
    assert replies == [b'{"refused": "hold"}']


def test_two_secure_routers_mesh_as_the_router_principal_and_carry_tokens_and_poses(profile: _Profile) -> None:
    """A second router of the secure profile connects to the first as the `router` principal (its
    certificate and password): a gateway's token and mocap's poses cross the mesh; a router without
    the mesh password is refused, and nothing crosses."""
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    certs = profile.directory / "certs"
    base = ["-m", "stack.router", "--config", str(profile.directory / "router.json5"), "--listen", endpoint]
    mesh = [*base, "--connect", profile.endpoint, "--mesh-password-file", str(certs / "router.password")]
    with started(mesh, profile.directory / "router2.log"):
        far = zenoh_client(endpoint, wait_s=10.0, access=profile.access("gateway"))
        near_gateway, near_mocap = profile.session("gateway"), profile.session("mocap")
        try:
            seen: list[str] = []
            far.liveliness().declare_subscriber(
                "gateway/vehicle9/alive/**", lambda s: seen.append(str(s.key_expr)), history=True
            )
            poses = _collect(far, "mocap/vehicle9/pose")
            time.sleep(WAIT_S)
            token = near_gateway.liveliness().declare_token("gateway/vehicle9/alive/gw-a/1")
            time.sleep(WAIT_S)
            near_mocap.put("mocap/vehicle9/pose", b"x")
            time.sleep(WAIT_S)
            token.undeclare()
            time.sleep(WAIT_S)
        finally:
            for session in (far, near_gateway, near_mocap):
                session.close()
    assert seen == ["gateway/vehicle9/alive/gw-a/1", "gateway/vehicle9/alive/gw-a/1"]  # PUT, then DELETE
    assert poses == [b"x"]
    intruder = f"tls/127.0.0.1:{free_tcp_port()}"
    with started([*base[:-1], intruder, "--connect", profile.endpoint], profile.directory / "router3.log"):
        far = zenoh_client(intruder, wait_s=10.0, access=profile.access("gateway"))
        near_mocap = profile.session("mocap")
        try:
            poses = _collect(far, "mocap/vehicle9/pose")
            time.sleep(2 * WAIT_S)
            near_mocap.put("mocap/vehicle9/pose", b"y")
            time.sleep(WAIT_S)
        finally:
            far.close()
            near_mocap.close()
    assert poses == [], "a router without the mesh password joined the mesh"
