"""Gravity is a preset parameter (optional, standard gravity by default) that the controller and
vehicle_sim's physics both read: a vehicle at the believed hover thrust hovers where the preset
says it flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gateway.config import CONFIG_DIR, ConfigError, load_vehicle
from gateway.control.vehicle import GRAVITY_M_S2
from vehicle_sim.errors import SimConfigError
from vehicle_sim.model import load_model
from vehicle_sim.physics import Environment, FleetParams, derivative

MARS = '\n[params.gravity]\nvalue = 3.72\nunit = "m/s^2"\nsource = "Mars, mean surface gravity"\n'


def _preset(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "iris-mars.toml"
    path.write_text((CONFIG_DIR / "vehicles" / "iris.toml").read_text() + extra)
    return path


def test_both_sides_read_the_presets_gravity_and_default_to_standard_gravity(tmp_path: Path) -> None:
    path = _preset(tmp_path, MARS)
    assert load_vehicle(path).gravity_m_s2 == 3.72
    assert load_model(path).gravity_m_s2 == 3.72
    earth = CONFIG_DIR / "vehicles" / "iris.toml"
    assert load_vehicle(earth).gravity_m_s2 == GRAVITY_M_S2 == load_model(earth).gravity_m_s2


def test_a_vehicle_at_the_controllers_hover_thrust_hovers_in_the_presets_gravity(tmp_path: Path) -> None:
    path = _preset(tmp_path, MARS)
    believed, model = load_vehicle(path), load_model(path)
    params = FleetParams.of([model])
    # Rotor speed giving the controller's hover thrust (T = 4 (c0 s + c s²), solved for s).
    c, c0 = model.thrust_coeff, model.thrust_coeff_linear
    per_rotor = believed.hover_thrust_n / 4.0
    speed = (-c0 + np.sqrt(c0 * c0 + 4.0 * c * per_rotor)) / (2.0 * c)
    x = np.zeros((1, 17))
    x[0, 2], x[0, 6], x[0, 13:17] = -1.0, 1.0, speed
    rates = derivative(x, np.full((1, 4), speed), params, Environment(np.zeros((1, 3)), np.zeros((1, 3))))
    assert abs(rates[0, 5]) < 1e-9  # no vertical acceleration
    assert believed.hover_thrust_n == pytest.approx(model.mass_kg * 3.72)


@pytest.mark.parametrize(
    ("extra", "rule"),
    [
        ('\n[params.gravity]\nvalue = 3.72\nunit = "g"\nsource = "x"\n', "unit"),
        ('\n[params.gravity]\nvalue = -9.8\nunit = "m/s^2"\nsource = "x"\n', "gravity"),
    ],
)
def test_a_bad_gravity_is_refused_by_both_loaders_naming_it(tmp_path: Path, extra: str, rule: str) -> None:
    path = _preset(tmp_path, extra)
    with pytest.raises(ConfigError, match=rule):
        load_vehicle(path)
    with pytest.raises(SimConfigError, match=rule):
        load_model(path)
