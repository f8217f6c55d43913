"""The simulated vehicle's truth parameters, read from the shared presets (configs/vehicles/*.toml).

vehicle_sim has its own reader (it never imports gateway); the schema is the same and a test
keeps the two in step. Rotor layout follows the paper's eq. 8 for ``plus`` (rotor 1 left, 2 back,
3 right, 4 front) and the same turned by 45 degrees for ``x``; rotors 1 and 3 spin about -e3,
2 and 4 about +e3 (the (-1)^i of eq. 3), which gives eq. 8's yaw row kappa (T1 - T2 + T3 - T4).
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vehicle_sim.errors import SimConfigError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
GRAVITY_M_S2 = 9.80665
PRESETS_DIR = Path(str(importlib.resources.files("mhg_configs"))) / "vehicles"
"""The shipped presets (configs/vehicles in a checkout, mhg_configs package data when installed)."""

PARAM_UNITS = {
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
    "gravity": "m/s^2",
}
REQUIRED = tuple(
    name for name in PARAM_UNITS if name not in ("rotor_inertia", "rotor_drag_coeff", "drag_bbar", "gravity")
)

SPIN = np.array([-1.0, 1.0, -1.0, 1.0])
"""Spin direction of rotors 1..4 about body +e3 (FRD z, down): the (-1)^i of eq. 3."""


@dataclass(frozen=True, slots=True, eq=False)
class VehicleModel:
    """Truth parameters of one simulated quadrotor (SI units)."""

    name: str
    mass_kg: float
    inertia_kg_m2: FloatArray
    arm_length_m: float
    frame: str
    thrust_coeff: float
    thrust_coeff_linear: float
    torque_ratio_m: float
    rotor_speed_max_rad_s: float
    motor_time_constant_s: float
    drag_cbar_s_per_m: float
    drag_bbar_s_per_m: float = 0.0
    rotor_inertia_kg_m2: float = 0.0
    gravity_m_s2: float = GRAVITY_M_S2
    """Where it flies (the preset's optional ``gravity``, standard gravity by default)."""
    rotor_xy_m: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        plus = self.arm_length_m * np.array([[0.0, -1.0], [-1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
        if self.frame == "plus":
            xy = plus
        elif self.frame == "x":
            c = math.cos(math.pi / 4)
            xy = plus @ np.array([[c, c], [-c, c]])
        else:
            raise ValueError(f"frame must be 'plus' or 'x', got {self.frame!r}")
        object.__setattr__(self, "rotor_xy_m", xy)

    def rotor_thrust_n(self, speed_rad_s: FloatArray) -> FloatArray:
        """Eq. 9 per rotor: C_T0 w + C_T w^2."""
        thrust: FloatArray = self.thrust_coeff_linear * speed_rad_s + self.thrust_coeff * speed_rad_s**2
        return thrust

    def rotor_speed_for(self, thrust_n: FloatArray) -> FloatArray:
        """Eq. 9 inverted: the rotor speed that gives ``thrust_n`` (>= 0)."""
        a, b = self.thrust_coeff, self.thrust_coeff_linear
        t = np.maximum(thrust_n, 0.0)
        speed: FloatArray = 2.0 * t / (b + np.sqrt(b * b + 4.0 * a * t) + 1e-300)
        return speed

    @property
    def max_rotor_thrust_n(self) -> float:
        """Thrust of one rotor at full speed."""
        return float(self.rotor_thrust_n(np.array(self.rotor_speed_max_rad_s)))

    @property
    def thrust_model_factor(self) -> float:
        """f of T/T_max = (1 - f) s + f s^2 with rotor speed proportional to the command s."""
        w = self.rotor_speed_max_rad_s
        quadratic = self.thrust_coeff * w * w
        return quadratic / (quadratic + self.thrust_coeff_linear * w)

    def mixer(self) -> FloatArray:
        """M with [T, tau_x, tau_y, tau_z] = M @ [T1..T4] (eq. 8 for the plus layout)."""
        x, y = self.rotor_xy_m[:, 0], self.rotor_xy_m[:, 1]
        return np.vstack((np.ones(4), -y, x, -SPIN * self.torque_ratio_m))

    def scaled(self, mass_scale: float = 1.0, thrust_scale: float = 1.0) -> VehicleModel:
        """The same vehicle with a heavier body or weaker rotors (robustness tests)."""
        return replace(
            self,
            mass_kg=self.mass_kg * mass_scale,
            thrust_coeff=self.thrust_coeff * thrust_scale,
            thrust_coeff_linear=self.thrust_coeff_linear * thrust_scale,
        )


def _params(doc: dict[str, Any], file: str) -> dict[str, float]:
    raw = doc.get("params")
    if not isinstance(raw, dict):
        raise SimConfigError(file, "params", "a [params.<name>] table per parameter is required")
    values = {}
    for name, entry in raw.items():
        key = f"params.{name}"
        if name not in PARAM_UNITS:
            raise SimConfigError(file, key, f"unknown parameter; known: {', '.join(sorted(PARAM_UNITS))}")
        if not isinstance(entry, dict) or not {"value", "unit", "source"} <= set(entry):
            raise SimConfigError(file, key, "must be a table with value, unit and source")
        value = entry["value"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
            raise SimConfigError(file, f"{key}.value", f"must be a finite number >= 0, got {value!r}")
        if entry["unit"] != PARAM_UNITS[name]:
            raise SimConfigError(file, f"{key}.unit", f"must be {PARAM_UNITS[name]!r}, got {entry['unit']!r}")
        values[name] = float(value)
    for name in REQUIRED:
        if name not in values:
            raise SimConfigError(file, f"params.{name}", "required by the simulator")
    return values


def load_model(path: Path) -> VehicleModel:
    """Read a vehicle preset; errors name the file, the key and the rule."""
    file = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as err:
        raise SimConfigError(file, "-", f"cannot be read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise SimConfigError(file, "-", f"is not valid TOML: {err}") from None
    p = _params(doc, file)
    frame = doc.get("frame", "plus")
    if frame not in ("plus", "x"):
        raise SimConfigError(file, "frame", f"must be 'plus' or 'x', got {frame!r}")
    model = VehicleModel(
        name=str(doc.get("name", path.stem)),
        mass_kg=p["mass"],
        inertia_kg_m2=np.array([p["inertia_xx"], p["inertia_yy"], p["inertia_zz"]]),
        arm_length_m=p["arm_length"],
        frame=frame,
        thrust_coeff=p["rotor_thrust_coeff"],
        thrust_coeff_linear=p["rotor_thrust_coeff_linear"],
        torque_ratio_m=p["rotor_torque_ratio"],
        rotor_speed_max_rad_s=p["rotor_speed_max"],
        motor_time_constant_s=p["motor_time_constant"],
        drag_cbar_s_per_m=p["drag_cbar"],
        drag_bbar_s_per_m=p.get("drag_bbar", 0.0),
        rotor_inertia_kg_m2=p.get("rotor_inertia", 0.0),
        gravity_m_s2=p.get("gravity", GRAVITY_M_S2),
    )
    if not 0.0 < model.gravity_m_s2 <= 30.0:
        raise SimConfigError(file, "params.gravity", f"must lie in (0, 30] m/s^2, got {model.gravity_m_s2}")
    if 4 * model.max_rotor_thrust_n <= model.mass_kg * model.gravity_m_s2:
        raise SimConfigError(file, "params.rotor_thrust_coeff", "four rotors at full speed cannot lift the vehicle")
    if min(model.inertia_kg_m2) <= 0 or model.motor_time_constant_s <= 0 or model.arm_length_m <= 0:
        raise SimConfigError(file, "params", "inertia, arm length and motor time constant must be positive")
    return model


def preset(name: str) -> VehicleModel:
    """A shipped preset by name (configs/vehicles/<name>.toml)."""
    return load_model(PRESETS_DIR / f"{name}.toml")
