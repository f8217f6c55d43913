"""gateway.toml: the shipped demo config loads; bad files name the file, the key and the rule."""

from __future__ import annotations

from pathlib import Path

import pytest

from gateway.config import ConfigError, load_gateway_config

ROOT = Path(__file__).resolve().parents[3]


def test_demo_config_loads_with_defaults_that_fly() -> None:
    config = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml")
    assert config.pose_key == "mocap/vehicle1/pose" and config.local_port == 14540
    assert config.settings.tuning.rate_hz == 16.0 and config.autostart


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
        ("laps = ", "-", "not valid TOML"),
    ],
)
def test_bad_configs_name_file_key_and_rule(tmp_path: Path, text: str, key: str, rule: str) -> None:
    path = tmp_path / "gateway.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_gateway_config(path)
    assert err.value.file == str(path) and err.value.key == key and rule in err.value.rule


def test_signing_key_file(tmp_path: Path) -> None:
    (tmp_path / "key.bin").write_bytes(bytes(range(1, 33)) + bytes(8))
    path = tmp_path / "gateway.toml"
    path.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    assert load_gateway_config(path).settings.signing_key == bytes(range(1, 33))
