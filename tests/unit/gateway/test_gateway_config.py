"""gateway.toml: the shipped demo config loads; bad files name the file, the key and the rule."""

from __future__ import annotations

from pathlib import Path

import pytest

from gateway import keygen
from gateway.config import ConfigError, load_gateway_config
from vehicle_sim.config import load_config

ROOT = Path(__file__).resolve().parents[3]


def test_demo_config_loads_with_defaults_that_fly() -> None:
    config = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml")
    (vehicle,) = config.vehicles
    assert (vehicle.settings.own_sysid, vehicle.settings.own_compid, vehicle.settings.own_type) == (200, 191, 6)
    assert vehicle.pose_key == "mocap/vehicle1/pose" and config.frame_key == "mocap/frame"
    assert vehicle.local_port == 14540
    assert vehicle.settings.tuning.rate_hz == 16.0 and config.autostart
    assert vehicle.settings.controller == "mpc"


@pytest.mark.parametrize(
    ("text", "key", "rule"),
    [
        ('[vehicle]\npreset = "blimp"\n', "vehicle.preset", "no preset"),
        ('[control]\ntuning = "aggressive"\n', "control.tuning", "unknown tuning preset"),
        ('[control]\ntuning = "paper"\n', "control.tuning", "nominal closed loop stable"),
        ("[control]\nrate_hz = true\n", "control.rate_hz", "must be float"),
        ('[mocap]\ndefault_frame = "x_up"\n', "mocap.default_frame", "must be one of"),
        ("[mocap]\norigin_ned_m = [1, 2]\n", "mocap.origin_ned_m", "three numbers"),
        ('[mavlink]\nsigning_key_file = "nope.bin"\n', "mavlink.signing_key_file", "cannot be read"),
        ('[zenoh]\nmode = "router"\n', "zenoh.mode", "peer or client"),
        ("[mission]\nlaps = 0\n", "mission", "laps must be"),
        ("[mission]\nlap = 2\n", "mission.lap", "unknown key"),
        ("[fleet]\n", "fleet", "unknown key"),
        ("[safety]\ngeofence = 3\n", "safety.geofence", "unknown key"),
        ("[safety]\ngeofence_max_ned_m = [1, 2]\n", "safety.geofence_max_ned_m", "three finite numbers"),
        ("[safety]\ngeofence_max_ned_m = [-9, 5, 0.0]\n", "safety", "must lie below"),
        ("[safety]\ngeofence_max_ned_m = [5, 5, 0.5]\n", "safety.geofence_max_ned_m", "below the ground"),
        ("[safety]\ngeofence_max_ned_m = [5, true, 0]\n", "safety.geofence_max_ned_m", "three finite numbers"),
        ("[safety]\nmin_height_m = -1\n", "safety.min_height_m", "must lie in"),
        ('[control]\ncontroller = "pid"\n', "control.controller", "must be one of mpc, mpc-constrained, cascade"),
        ("[control]\nmax_tilt_deg = 85.0\n", "control.max_tilt_deg", "must lie in 5..80 degrees"),
        ('[vehicle]\nname = "a"\n[[vehicles]]\nname = "b"\n', "vehicles", "not both"),
        ("vehicles = 3\n", "vehicles", "array of tables"),
        ('[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "a"\n', "vehicles[1].name", "already vehicles[0]"),
        (
            '[[vehicles]]\nname = "a"\nlocal_port = 14541\nsysid = 2\n[[vehicles]]\nname = "b"\n',
            "vehicles[1].sysid",
            "system 2 on UDP 14541 is already vehicles[0]'s",
        ),
        ('[[vehicles]]\nname = "a"\ncontroller = "lqr"\n', "vehicles[0].controller", "must be one of"),
        ('[[vehicles]]\nname = "a"\nrate_hz = 10.0\n', "vehicles[0].rate_hz", "unknown key"),
        ('[mocap]\nbody = "x"\n[[vehicles]]\nname = "a"\n', "mocap.body", "per [[vehicles]] entry"),
        ('[[vehicles]]\nname = "a"\nbody = "twenty-one-bytes-long"\n', "vehicles[0].body", "20-byte body name"),
        ("[mocap]\nframe_key = 7\n", "mocap.frame_key", "must be str"),
        ("[mavlink]\nsystem_id = 255\n", "mavlink.system_id", "must be 1..254"),
        ("[mavlink]\ncomponent_id = 0\n", "mavlink.component_id", "must be 1..255"),
        ('[mavlink]\nmav_type = "quadrotor"\n', "mavlink.mav_type", "must be one of gcs, onboard_controller"),
        ("[mavlink]\nsystem_id = 1\n", "vehicle.sysid", "the gateway's own mavlink.system_id"),
        ('[[vehicles]]\nname = "a"\nsysid = 0\n', "vehicles[0].sysid", "1..254"),
        ("laps = ", "-", "not valid TOML"),
        ('[ownership]\ngateway_id = "host/a"\n', "ownership.gateway_id", "letters, digits"),
        ("[ownership]\ngrace_s = 5\n", "ownership.grace_s", "must lie in 0..2 s"),
        ("[ownership]\nlease = 1\n", "ownership.lease", "unknown key"),
        ('[vehicle]\nrole = "spare"\n', "vehicle.role", "must be primary or standby"),
        ('[[vehicles]]\nname = "a"\nrole = "backup"\n', "vehicles[0].role", "must be primary or standby"),
        ("[zenoh]\nlease_s = 0.01\n", "zenoh.lease_s", "must lie in 0.1..60 s"),
    ],
)
def test_bad_configs_name_file_key_and_rule(tmp_path: Path, text: str, key: str, rule: str) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_gateway_config(path)
    assert err.value.file == str(path) and err.value.key == key and rule in err.value.rule


def _key(path: Path, fill: int, mode: int = 0o600) -> bytes:
    key = bytes([fill]) * 32
    path.write_bytes(key + bytes(8))
    path.chmod(mode)
    return key


def test_signing_key_file(tmp_path: Path) -> None:
    key = _key(tmp_path / "key.bin", 3)
    path = tmp_path / "gateway.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    settings = load_gateway_config(path).vehicles[0].settings
    assert settings.signing_key == key
    assert settings.unsigned_allowed == frozenset({109})  # RADIO_STATUS by default, HEARTBEAT not


def test_a_key_file_others_may_read_is_refused(tmp_path: Path) -> None:
    _key(tmp_path / "key.bin", 3, mode=0o644)
    path = tmp_path / "gateway.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    with pytest.raises(ConfigError, match="chmod 600") as err:
        load_gateway_config(path)
    assert err.value.key == "mavlink.signing_key_file"


def test_each_fleet_vehicle_may_have_its_own_key_and_the_unsigned_list_is_configurable(tmp_path: Path) -> None:
    shared, own = _key(tmp_path / "shared.bin", 1), _key(tmp_path / "own.bin", 2)
    path = tmp_path / "gateway.toml"
    path.write_text(
        '[mavlink]\nsigning_key_file = "shared.bin"\nunsigned_allowed = ["RADIO_STATUS", "ADSB_VEHICLE"]\n'
        '[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "b"\nsigning_key_file = "own.bin"\n'
    )
    vehicles = load_gateway_config(path).vehicles
    assert [v.settings.signing_key for v in vehicles] == [shared, own]
    assert vehicles[0].settings.unsigned_allowed == frozenset({109, 246})
    path.write_text('[mavlink]\nunsigned_allowed = ["HEARTBEET"]\n')
    with pytest.raises(ConfigError, match="not a MAVLink message name"):
        load_gateway_config(path)


def test_keygen_writes_a_0600_key_that_both_loaders_take_and_never_overwrites(tmp_path: Path) -> None:
    key = tmp_path / "key.bin"
    assert keygen.main([str(key)]) == 0
    assert key.stat().st_mode & 0o777 == 0o600 and len(key.read_bytes()) == 40
    assert keygen.main([str(key)]) == 2
    path = tmp_path / "gateway.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    sim = tmp_path / "sim.toml"
    sim.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    assert load_gateway_config(path).vehicles[0].settings.signing_key == load_config(sim).settings.signing_key


def test_the_fleet_config_gives_each_vehicle_its_instance_port_sysid_and_keys() -> None:
    config = load_gateway_config(ROOT / "configs" / "gateway" / "fleet.toml")
    assert [v.name for v in config.vehicles] == ["vehicle1", "vehicle2", "vehicle3", "vehicle4"]
    assert [v.local_port for v in config.vehicles] == [14540, 14541, 14542, 14543]
    assert [v.settings.target_sysid for v in config.vehicles] == [1, 2, 3, 4]
    assert [v.pose_key for v in config.vehicles] == [f"mocap/vehicle{i}/pose" for i in range(1, 5)]
    assert [v.settings.controller for v in config.vehicles] == ["mpc", "mpc", "mpc", "cascade"]
    assert all(v.settings.vehicle.name == "hummingbird" for v in config.vehicles)


def test_a_large_fleet_defaults_to_px4_sitl_ports_and_shares_the_last_by_system_id(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text("".join(f'[[vehicles]]\nname = "v{i}"\n' for i in range(12)))
    vehicles = load_gateway_config(path).vehicles
    assert [v.local_port for v in vehicles] == [14540 + i for i in range(10)] + [14549, 14549]
    assert [v.settings.target_sysid for v in vehicles] == list(range(1, 13))


def test_a_cascade_vehicle_is_not_refused_for_an_mpc_tuning_it_does_not_fly(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text('[control]\ncontroller = "cascade"\ntuning = "paper"\n')  # paper is unstable on the iris
    assert load_gateway_config(path).vehicles[0].settings.controller == "cascade"


def test_the_geofence_is_read_from_the_safety_table(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text("[safety]\ngeofence_min_ned_m = [-1, -2, -3]\ngeofence_max_ned_m = [1, 20, 0]\n")
    settings = load_gateway_config(path).vehicles[0].settings
    fence = settings.safety
    assert list(fence.geofence_min_ned_m) == [-1, -2, -3] and list(fence.geofence_max_ned_m) == [1, 20, 0]


def test_a_fleet_vehicle_may_have_its_own_fence_and_keeps_the_shared_margins(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(
        "[safety]\ngeofence_min_ned_m = [-5, -5, -3]\ngeofence_max_ned_m = [5, 5, 0]\nmin_height_m = 0.4\n"
        '[[vehicles]]\nname = "a"\n'
        '[[vehicles]]\nname = "b"\ngeofence_min_ned_m = [1, 1, -2]\ngeofence_max_ned_m = [3, 3, 0]\n'
    )
    a, b = (v.settings.safety for v in load_gateway_config(path).vehicles)
    assert list(a.geofence_min_ned_m) == [-5, -5, -3] and list(a.geofence_max_ned_m) == [5, 5, 0]
    assert list(b.geofence_min_ned_m) == [1, 1, -2] and list(b.geofence_max_ned_m) == [3, 3, 0]
    assert a.min_height_m == b.min_height_m == 0.4


@pytest.mark.parametrize(
    ("entry", "key", "rule"),
    [
        ("geofence_min_ned_m = [1, 1, -2]\ngeofence_max_ned_m = [0, 3, 0]\n", "vehicles[0]", "must lie below"),
        ("geofence_max_ned_m = [3, 3, 0.5]\n", "vehicles[0].geofence_max_ned_m", "below the ground"),
        ('geofence_min_ned_m = [1, "x", -2]\n', "vehicles[0].geofence_min_ned_m", ""),
    ],
)
def test_a_fleet_vehicles_own_fence_is_checked_as_the_shared_one(
    tmp_path: Path, entry: str, key: str, rule: str
) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(f'[[vehicles]]\nname = "a"\n{entry}')
    with pytest.raises(ConfigError) as err:
        load_gateway_config(path)
    assert key in str(err.value) and rule in str(err.value)


def test_per_body_keys_alone_allow_a_long_body_name(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text('[mocap]\nframe_key = ""\nbody = "a-body-name-longer-than-twenty-bytes"\n')
    config = load_gateway_config(path)
    assert config.frame_key == "" and config.vehicles[0].pose_key == "mocap/a-body-name-longer-than-twenty-bytes/pose"


def test_a_shared_fleet_config_gives_each_vehicle_its_role_and_the_gateway_its_id_and_lease(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(
        '[ownership]\ngateway_id = "lab-host-2"\ngrace_s = 0.2\n[zenoh]\nlease_s = 0.4\n'
        '[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "b"\nrole = "standby"\n'
    )
    config = load_gateway_config(path)
    assert [v.role.value for v in config.vehicles] == ["primary", "standby"]
    assert config.ownership.gateway_id == "lab-host-2" and config.ownership.settings.grace_s == 0.2
    assert config.zenoh.lease_s == 0.4


def test_the_default_gateway_id_is_the_host_name_as_one_key_chunk(tmp_path: Path) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text("")
    gateway_id = load_gateway_config(path).ownership.gateway_id
    assert gateway_id and "/" not in gateway_id and len(gateway_id) <= 64
