"""docker/: the configs the compose services read are valid, and the lab router's ACL is the
secure profile's, word for word (only the certificate paths differ: compose secrets)."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

from gateway.config import load_gateway_config
from mocap.config import load_config as load_mocap_config
from vehicle_sim.config import load_config as load_sim_config

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker" / "configs"


def test_the_sim_profile_configs_load_and_agree_on_ports() -> None:
    gateway = load_gateway_config(DOCKER / "gateway.toml")
    sim = load_sim_config(DOCKER / "vehicle_sim.toml")
    load_mocap_config(DOCKER / "mocap.toml")
    assert gateway.vehicles[0].local_port == sim.vehicles[0].offboard_remote[1]
    assert gateway.service.metrics_port == 9464 and sim.metrics_port == 9465  # the compose healthchecks
    assert not gateway.exit_when_landed  # make compose-demo reads the landing from its status


def test_the_lab_router_acl_is_the_secure_profiles() -> None:
    def acl(path: Path) -> object:
        return json.loads(zenoh.Config.from_file(str(path)).get_json("access_control"))

    assert acl(DOCKER / "router-lab.json5") == acl(ROOT / "configs" / "secure" / "router.json5")
