"""Vehicle presets: every parameter has a unit and a source; bad files say file, key and rule."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gateway.config import CONFIG_DIR, PARAM_UNITS, ConfigError, load_vehicle, shipped_vehicle, shipped_vehicle_names
from gateway.control.vehicle import GRAVITY_M_S2, ThrustCurve


def test_shipped_presets_cover_the_weight_classes() -> None:
    masses = sorted(shipped_vehicle(name).mass_kg for name in shipped_vehicle_names())
    assert masses[0] <= 0.05
    assert any(0.3 <= m <= 0.7 for m in masses)
    assert any(1.2 <= m <= 2.0 for m in masses)


@pytest.mark.parametrize("name", shipped_vehicle_names())
def test_every_parameter_has_value_unit_and_source(name: str) -> None:
    doc = tomllib.loads((CONFIG_DIR / "vehicles" / f"{name}.toml").read_text())
    for key, entry in doc["params"].items():
        assert entry["unit"] == PARAM_UNITS[key]
        assert len(entry["source"]) > 10


@pytest.mark.parametrize("name", shipped_vehicle_names())
def test_lumped_drag_matches_the_rotor_drag_it_is_derived_from(name: str) -> None:
    p = {
        k: v["value"]
        for k, v in tomllib.loads((CONFIG_DIR / "vehicles" / f"{name}.toml").read_text())["params"].items()
    }
    w_hover = math.sqrt(p["mass"] * GRAVITY_M_S2 / (4 * p["rotor_thrust_coeff"]))
    derived = p["rotor_drag_coeff"] / (p["rotor_thrust_coeff"] * w_hover)
    assert p["drag_cbar"] == pytest.approx(derived, rel=0.01)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "v.toml"
    path.write_text(text)
    return path


GOOD = """
name = "t"
[params.mass]
value = 1.0
unit = "kg"
source = "a scale"
[params.drag_cbar]
value = 0.01
unit = "s/m"
source = "a flight test"
[params.rotor_thrust_coeff]
value = 1e-5
unit = "N s^2/rad^2"
source = "a thrust stand"
[params.rotor_thrust_coeff_linear]
value = 0.0
unit = "N s/rad"
source = "a thrust stand"
[params.rotor_speed_max]
value = 1000.0
unit = "rad/s"
source = "the datasheet"
"""


def test_a_good_file_loads(tmp_path: Path) -> None:
    vehicle = load_vehicle(_write(tmp_path, GOOD))
    assert vehicle.thrust_curve.max_thrust_n == pytest.approx(40.0)


@pytest.mark.parametrize(
    ("edit", "key", "rule"),
    [
        (('unit = "kg"', 'unit = "g"'), "params.mass.unit", "must be 'kg'"),
        (('source = "a scale"', 'source = ""'), "params.mass.source", "must name where"),
        (("value = 1.0", "value = -1.0"), "params.mass.value", ">= 0"),
        (("value = 1.0", 'value = "heavy"'), "params.mass.value", "finite number"),
        (("[params.mass]", "[params.masss]"), "params.masss", "unknown parameter"),
        (("value = 1e-5", "value = 1e-7"), "params", "cannot lift"),
        (
            ('source = "the datasheet"\n', 'source = "the datasheet"\n[params.arm_length]\nvalue = 1.0\n'),
            "arm_length",
            "missing unit, source",
        ),
    ],
)
def test_bad_files_name_file_key_and_rule(tmp_path: Path, edit: tuple[str, str], key: str, rule: str) -> None:
    path = _write(tmp_path, GOOD.replace(*edit, 1))
    with pytest.raises(ConfigError) as err:
        load_vehicle(path)
    assert str(path) in str(err.value)
    assert key in err.value.key
    assert rule in err.value.rule


def test_missing_control_parameter_is_named(tmp_path: Path) -> None:
    text = GOOD.split("[params.rotor_speed_max]", maxsplit=1)[0]
    with pytest.raises(ConfigError, match=r"params\.rotor_speed_max: required by the controller"):
        load_vehicle(_write(tmp_path, text))


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot be read"):
        load_vehicle(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "name = "))


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_thrust_curve_normalise_inverts_thrust(s: float, f: float) -> None:
    curve = ThrustCurve(20.0, f)
    assert curve.normalise(curve.thrust_n(s)) == pytest.approx(s, abs=1e-9)
