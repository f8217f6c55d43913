"""vehicle_sim config files: defaults that fly, and errors that name the file, the key and the rule."""

from __future__ import annotations

from pathlib import Path

import pytest

from vehicle_sim.config import load_config
from vehicle_sim.errors import SimConfigError
from vehicle_sim.model import load_model


def test_defaults_are_one_vehicle_on_px4_ports() -> None:
    config = load_config(None)
    (vehicle,) = config.vehicles
    assert (vehicle.sysid, vehicle.offboard_local_port, vehicle.offboard_remote) == (1, 14580, ("127.0.0.1", 14540))
    assert (vehicle.gcs_local_port, vehicle.gcs_remote) == (18570, ("127.0.0.1", 14550))


def test_instances_take_consecutive_ids_and_ports(tmp_path: Path) -> None:
    path = tmp_path / "sim.toml"
    sim = '[sim]\nvehicles = 3\npreset = "hummingbird"\n'
    link = '[link]\nprofile = "paper-16hz"\n[link.uplink]\nloss = 0.1\nlatency_s = 0.02\n'
    path.write_text(sim + link)
    config = load_config(path)
    assert [v.sysid for v in config.vehicles] == [1, 2, 3]
    assert [v.offboard_local_port for v in config.vehicles] == [14580, 14581, 14582]
    assert [v.offboard_remote[1] for v in config.vehicles] == [14540, 14541, 14542]
    up = config.settings.uplink
    assert (up.rate_limit_hz, up.loss, up.latency_s) == (16.0, 0.1, 0.02)  # the profile, with overrides


def test_vehicles_stand_in_rows_of_columns(tmp_path: Path) -> None:
    path = tmp_path / "sim.toml"
    path.write_text("[sim]\nvehicles = 5\nspacing_m = 2.0\ncolumns = 2\n")
    starts = [v.start_ned_m.tolist() for v in load_config(path).vehicles]
    assert starts == [[0, 0, 0], [0, 2, 0], [2, 0, 0], [2, 2, 0], [4, 0, 0]]
    path.write_text("[sim]\nvehicles = 3\nspacing_m = 1.5\n")  # by default one row, along east
    assert [v.start_ned_m.tolist() for v in load_config(path).vehicles] == [[0, 0, 0], [0, 1.5, 0], [0, 3, 0]]


@pytest.mark.parametrize(
    ("text", "key", "rule"),
    [
        ("[sim]\nvehicles = 0\n", "sim.vehicles", "1..254"),
        ("[sim]\nvehicles = 3\ncolumns = 4\n", "sim.columns", "must be 1..3"),
        ('[sim]\npreset = "blimp"\n', "sim.preset", "no preset 'blimp'"),
        ("[sim]\nvehicls = 2\n", "sim.vehicls", "unknown key"),
        ('[link]\nprofile = "fast"\n', "link.profile", "no profile 'fast'"),
        ("[link.uplink]\nloss = 2.0\n", "link.uplink", "loss must lie in [0, 1]"),
        ("[disturbance]\nwind_ned_m_s = [1, 2]\n", "disturbance.wind_ned_m_s", "three numbers"),
        ("[disturbance]\nmass_scale = 3.0\n", "disturbance", "0.5..2"),
        ('[mavlink]\nsigning_key_file = "missing.bin"\n', "mavlink.signing_key_file", "cannot be read"),
        ("[params]\nCOM_OF_LOSS = 1.0\n", "params.COM_OF_LOSS", "unknown PX4 parameter"),
        ('[zenoh]\nmode = "router"\n', "zenoh.mode", "peer or client"),
        ("[sim]\nseed = 1.5\n", "sim.seed", "must be int"),
        ("vehicles = ", "-", "not valid TOML"),
    ],
)
def test_bad_configs_name_file_key_and_rule(tmp_path: Path, text: str, key: str, rule: str) -> None:
    path = tmp_path / "sim.toml"
    path.write_text(text)
    with pytest.raises(SimConfigError) as err:
        load_config(path)
    assert err.value.file == str(path)
    assert err.value.key == key
    assert rule in err.value.rule


def test_signing_key_file_must_be_forty_bytes(tmp_path: Path) -> None:
    (tmp_path / "key.bin").write_bytes(b"\x01" * 32)
    (tmp_path / "key.bin").chmod(0o600)
    path = tmp_path / "sim.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    with pytest.raises(SimConfigError, match="40 bytes"):
        load_config(path)


def test_a_signing_key_file_others_may_read_is_refused(tmp_path: Path) -> None:
    (tmp_path / "key.bin").write_bytes(b"\x01" * 40)
    (tmp_path / "key.bin").chmod(0o640)
    path = tmp_path / "sim.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    with pytest.raises(SimConfigError, match="chmod 600"):
        load_config(path)


def test_bad_preset_files(tmp_path: Path) -> None:
    path = tmp_path / "v.toml"
    path.write_text('[params.mass]\nvalue = 1.0\nunit = "g"\nsource = "scale"\n')
    with pytest.raises(SimConfigError, match=r"params\.mass\.unit: must be 'kg'"):
        load_model(path)


@pytest.mark.parametrize("name", ["demo.toml", "fleet.toml"])
def test_shipped_sim_configs_load(name: str) -> None:
    config = load_config(Path(__file__).resolve().parents[3] / "configs" / "sim" / name)
    assert config.vehicles
