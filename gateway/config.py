"""Vehicle presets (configs/vehicles/*.toml) into the controller's VehicleParams.

A preset lists each physical parameter as a table ``[params.<name>]`` with ``value``, ``unit``
and ``source``. Every parameter must carry all three and the unit must be the one named below,
so a preset in grams or rpm is refused at load time rather than flown. Errors name the file,
the key and the rule. vehicle_sim reads the same files with its own reader (the packages meet
only on the wire), which is why the schema is written out here and in docs/control.md.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

from gateway.control.vehicle import ThrustCurve, VehicleParams

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
"""The project's config tree (next to the package in a source checkout)."""

PARAM_UNITS: Mapping[str, str] = {
    "mass": "kg",
    "inertia_xx": "kg m^2",
    "inertia_yy": "kg m^2",
    "inertia_zz": "kg m^2",
    "arm_length": "m",
    "rotor_thrust_coeff": "N s^2/rad^2",
    "rotor_thrust_coeff_linear": "N s/rad",
    "rotor_torque_ratio": "m",
    "rotor_speed_max": "rad/s",
    "motor_time_constant": "s",
    "rotor_drag_coeff": "N s/(rad m)",
    "drag_cbar": "s/m",
    "drag_bbar": "s/m",
    "rotor_inertia": "kg m^2",
}
"""Every parameter a preset may hold, with the only unit accepted for it."""

CONTROL_PARAMS = ("mass", "drag_cbar", "rotor_thrust_coeff", "rotor_thrust_coeff_linear", "rotor_speed_max")
"""The parameters the controller needs; the others are for the simulator."""


class ConfigError(ValueError):
    """A config file that cannot be used: names the file, the key and the rule broken."""

    def __init__(self, file: str, key: str, rule: str) -> None:
        self.file, self.key, self.rule = file, key, rule
        super().__init__(f"{file}: {key}: {rule}")


def parse_vehicle_params(doc: Mapping[str, object], file: str) -> dict[str, float]:
    """Validated parameter values by name, from a parsed preset document."""
    params = doc.get("params")
    if not isinstance(params, Mapping):
        raise ConfigError(file, "params", "a [params.<name>] table per parameter is required")
    values: dict[str, float] = {}
    for name, entry in params.items():
        key = f"params.{name}"
        if name not in PARAM_UNITS:
            raise ConfigError(file, key, f"unknown parameter; known: {', '.join(sorted(PARAM_UNITS))}")
        if not isinstance(entry, Mapping):
            raise ConfigError(file, key, "must be a table with value, unit and source")
        missing = [field for field in ("value", "unit", "source") if field not in entry]
        if missing:
            raise ConfigError(file, key, f"missing {', '.join(missing)}")
        value, unit, source = entry["value"], entry["unit"], entry["source"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(file, f"{key}.value", f"must be a finite number, got {value!r}")
        if unit != PARAM_UNITS[name]:
            raise ConfigError(file, f"{key}.unit", f"must be {PARAM_UNITS[name]!r}, got {unit!r}")
        if not isinstance(source, str) or not source.strip():
            raise ConfigError(file, f"{key}.source", "must name where the value comes from")
        if value < 0:
            raise ConfigError(file, f"{key}.value", f"must be >= 0, got {value}")
        values[name] = float(value)
    for name in CONTROL_PARAMS:
        if name not in values:
            raise ConfigError(file, f"params.{name}", "required by the controller")
    return values


def vehicle_from_document(doc: Mapping[str, object], file: str) -> VehicleParams:
    """The controller's VehicleParams from a parsed preset document."""
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(file, "name", "a non-empty string is required")
    p = parse_vehicle_params(doc, file)
    w_max = p["rotor_speed_max"]
    linear, quadratic = p["rotor_thrust_coeff_linear"] * w_max, p["rotor_thrust_coeff"] * w_max**2
    if linear + quadratic <= 0:
        raise ConfigError(file, "params.rotor_thrust_coeff", "the rotors produce no thrust at full speed")
    try:
        return VehicleParams(
            name=name,
            mass_kg=p["mass"],
            drag_cbar_s_per_m=p["drag_cbar"],
            thrust_curve=ThrustCurve(4.0 * (linear + quadratic), quadratic / (linear + quadratic)),
        )
    except ValueError as err:
        raise ConfigError(file, "params", str(err)) from err


def load_vehicle(path: Path) -> VehicleParams:
    """Read and validate one vehicle preset file."""
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except OSError as err:
        raise ConfigError(str(path), "-", f"cannot be read: {err.strerror}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(path), "-", f"is not valid TOML: {err}") from err
    return vehicle_from_document(doc, str(path))


def shipped_vehicle(name: str) -> VehicleParams:
    """A preset shipped in configs/vehicles by its file stem (e.g. 'iris')."""
    return load_vehicle(CONFIG_DIR / "vehicles" / f"{name}.toml")


def shipped_vehicle_names() -> list[str]:
    """The names of all shipped vehicle presets."""
    return sorted(p.stem for p in (CONFIG_DIR / "vehicles").glob("*.toml"))
