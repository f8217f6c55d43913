"""The gateway's config: vehicle presets (configs/vehicles/*.toml) and the process config (gateway.toml).

A preset lists each physical parameter as a table ``[params.<name>]`` with ``value``, ``unit``
and ``source``. Every parameter must carry all three and the unit must be the one named below,
so a preset in grams or rpm is refused at load time rather than flown. Errors name the file,
the key and the rule. vehicle_sim reads the same files with its own reader (the packages meet
only on the wire), which is why the schema is written out here and in docs/control.md.
"""

from __future__ import annotations

import importlib.resources
import math
import socket
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gateway.autopilots import AUTOPILOTS
from gateway.commands import SafetySettings
from gateway.control.constrained import ConstrainedMoves
from gateway.control.constraints import Limits
from gateway.control.controller import CONTROLLER_KINDS
from gateway.control.errors import TuningRejected
from gateway.control.tuning import design, preset
from gateway.control.vehicle import GRAVITY_M_S2, ThrustCurve, VehicleParams
from gateway.core import GatewaySettings
from gateway.frame_wire import FRAME_KEY
from gateway.frame_wire import NAME_BYTES as FRAME_NAME_BYTES
from gateway.frames import FRAME_IDS, MocapAlignment
from gateway.ingest import IngestSettings
from gateway.mavlink_session import GATEWAY_COMPID, GATEWAY_SYSID, VISION_FRAMES
from gateway.ownership import OwnershipSettings, Role, valid_gateway_id
from mhg_common.mavlink_signing import parse_key_file
from mhg_common.zenoh_access import ACCESS_KEYS, AccessError, ZenohAccess, access_from_table

CONFIG_DIR = Path(str(importlib.resources.files("mhg_configs")))
"""The shipped config tree: configs/ in a checkout, the mhg_configs package data when installed."""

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
    "gravity": "m/s^2",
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
    gravity = p.get("gravity", GRAVITY_M_S2)  # optional: where the lab is (standard gravity)
    if not 0.0 < gravity <= 30.0:
        raise ConfigError(file, "params.gravity", f"must lie in (0, 30] m/s^2, got {gravity}")
    try:
        return VehicleParams(
            name=name,
            mass_kg=p["mass"],
            drag_cbar_s_per_m=p["drag_cbar"],
            thrust_curve=ThrustCurve(4.0 * (linear + quadratic), quadratic / (linear + quadratic)),
            gravity_m_s2=gravity,
        )
    except ValueError as err:
        raise ConfigError(file, "params", str(err)) from err


def _read_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a document; unreadable or invalid files are a ConfigError naming the file."""
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except OSError as err:
        raise ConfigError(str(path), "-", f"cannot be read: {err.strerror}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(path), "-", f"is not valid TOML: {err}") from err


def load_vehicle(path: Path) -> VehicleParams:
    """Read and validate one vehicle preset file."""
    return vehicle_from_document(_read_toml(path), str(path))


def shipped_vehicle(name: str) -> VehicleParams:
    """A preset shipped in configs/vehicles by its file stem (e.g. 'iris')."""
    return load_vehicle(CONFIG_DIR / "vehicles" / f"{name}.toml")


def shipped_vehicle_names() -> list[str]:
    """The names of all shipped vehicle presets."""
    return sorted(p.stem for p in (CONFIG_DIR / "vehicles").glob("*.toml"))


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How the gateway joins Zenoh (multicast scouting off unless asked for)."""

    mode: str = "client"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    multicast_scouting: bool = False
    access: ZenohAccess = field(default_factory=ZenohAccess)
    lease_s: float | None = None
    """Zenoh's transport lease: how long the routers wait for this session before they drop it and
    its tokens (None: Zenoh's 10 s). Shared fleets set it short (docs/scale-out.md)."""


@dataclass(frozen=True, slots=True, eq=False)
class VehicleConfig:
    """One vehicle the gateway flies: its names on Zenoh, its MAVLink port and its core's settings."""

    name: str
    body: str
    pose_key: str
    local_port: int
    settings: GatewaySettings
    provisioning_link_trusted: bool = False
    """Whether this vehicle's link may carry SETUP_SIGNING (the key in the clear): a USB or wired
    bench link, never a radio (docs/security.md)."""
    role: Role = Role.PRIMARY
    """Whether this gateway claims the vehicle when it starts (primary) or only takes it over from
    a failed owner (standby): gateway/ownership.py."""


@dataclass(frozen=True, slots=True)
class OwnershipConfig:
    """``[ownership]``: this gateway's id among the gateways sharing a fleet, and the rule's timings."""

    gateway_id: str
    settings: OwnershipSettings = field(default_factory=OwnershipSettings)


@dataclass(frozen=True, slots=True)
class ServiceSettings:
    """How the process runs as a service ([service]); SIGHUP reloads log_level and status_hz."""

    log_level: str = "INFO"
    status_hz: float = 10.0
    metrics_host: str = "127.0.0.1"
    metrics_port: int = 0
    """The Prometheus endpoint (/metrics); 0: none."""
    log_rotate_mb: float = 64.0


@dataclass(frozen=True, slots=True, eq=False)
class GatewayProcessConfig:
    """The validated gateway config: the vehicles one process flies, how it joins Zenoh, its mission."""

    file: str
    vehicles: tuple[VehicleConfig, ...]
    bind_host: str = "127.0.0.1"
    zenoh: ZenohSettings = ZenohSettings()
    autostart: bool = False
    exit_when_landed: bool = False
    service: ServiceSettings = ServiceSettings()
    frame_key: str = FRAME_KEY
    """Where whole mocap frames arrive (every body of a capture in one sample); "" for none."""
    ownership: OwnershipConfig = field(default_factory=lambda: OwnershipConfig(default_gateway_id()))


def _typed(file: str, table: Mapping[str, object], prefix: str, name: str, kind: type, default: object) -> Any:
    if name not in table:
        return default
    value = table[name]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        raise ConfigError(file, f"{prefix}.{name}", f"must be {kind.__name__}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(file, f"{prefix}.{name}", "must be finite")
    return value


def _known(file: str, table: object, prefix: str, keys: set[str]) -> Mapping[str, object]:
    if not isinstance(table, Mapping):
        raise ConfigError(file, prefix, "must be a table")
    unknown = sorted(set(table) - keys)
    if unknown:
        raise ConfigError(file, f"{prefix}.{unknown[0]}" if prefix else unknown[0], "unknown key (a typo?)")
    return table


SITL_MAX_PORT_OFFSET = 9
"""PX4 SITL's offboard link sends instance i to 14540 + min(i, 9) (px4-rc.mavlink): instances 9
and up share 14549. The gateway's default ports follow, from ``[mavlink] local_port``."""
FLEET_ENTRY_KEYS = {
    "name",
    "preset",
    "sysid",
    "controller",
    "body",
    "key",
    "local_port",
    "yaw_offset_deg",
    "origin_ned_m",
    "signing_key_file",
    "autopilot",
    "geofence_min_ned_m",
    "geofence_max_ned_m",
    "role",
}
"""What one ``[[vehicles]]`` entry may set; everything else is shared by the whole fleet. A
vehicle's own fence corners replace the ``[safety]`` ones for it (each vehicle of a fleet kept to
its own slot); the margins stay shared."""


def gateway_from_document(doc: Mapping[str, object], file: str) -> GatewayProcessConfig:
    """Validate a parsed gateway.toml: one ``[vehicle]`` or a fleet of ``[[vehicles]]``."""
    _known(
        file,
        doc,
        "",
        {"vehicle", "vehicles", "control", "mocap", "mavlink", "zenoh", "mission", "safety", "service", "ownership"},
    )
    if "vehicle" in doc and "vehicles" in doc:
        raise ConfigError(file, "vehicles", "give either [vehicle] (one) or [[vehicles]] (a fleet), not both")
    fleet = doc.get("vehicles")
    if fleet is not None and not (isinstance(fleet, list) and fleet and all(isinstance(e, Mapping) for e in fleet)):
        raise ConfigError(file, "vehicles", "must be an array of tables ([[vehicles]]), at least one")
    c = _known(file, doc.get("control", {}), "control", {"controller", "tuning", "rate_hz", "max_tilt_deg"})
    m = _known(
        file,
        doc.get("mocap", {}),
        "mocap",
        {
            "body",
            "key",
            "frame_key",
            "default_frame",
            "shared_clock",
            "ros_stamps",
            "yaw_offset_deg",
            "origin_ned_m",
            "stale_after_s",
        },
    )
    ml = _known(
        file,
        doc.get("mavlink", {}),
        "mavlink",
        {
            "local_port",
            "bind_host",
            "link_latency_s",
            "uplink_rate_hz",
            "signing_key_file",
            "unsigned_allowed",
            "provisioning_link_trusted",
            "trim_telemetry",
            "system_id",
            "component_id",
            "mav_type",
            "vision_hz",
            "vision_frame",
            "autopilot",
        },
    )
    z = _known(file, doc.get("zenoh", {}), "zenoh", {"mode", "connect", "multicast_scouting", "lease_s", *ACCESS_KEYS})
    mission_keys = {"autostart", "altitude_m", "laps", "exit_when_landed", "step_test"}
    mi = _known(file, doc.get("mission", {}), "mission", mission_keys)
    sa = _known(
        file,
        doc.get("safety", {}),
        "safety",
        {"geofence_min_ned_m", "geofence_max_ned_m", "min_height_m", "stopping_margin_m", "max_deceleration_m_s2"},
    )
    fence = _safety(file, sa)
    if fleet is None:
        single = _known(file, doc.get("vehicle", {}), "vehicle", {"name", "preset", "sysid", "role"})
        vehicles: tuple[VehicleConfig, ...] = (_vehicle(file, "vehicle", single, 0, c, m, ml, mi, fence),)
    else:
        vehicles = tuple(
            _vehicle(
                file, f"vehicles[{i}]", _known(file, e, f"vehicles[{i}]", FLEET_ENTRY_KEYS), i, c, m, ml, mi, fence
            )
            for i, e in enumerate(fleet)
        )
    for what in ("name", "body"):
        seen: dict[object, int] = {}
        for i, vehicle in enumerate(vehicles):
            value = getattr(vehicle, what)
            if value in seen:
                raise ConfigError(file, f"vehicles[{i}].{what}", f"{value!r} is already vehicles[{seen[value]}]'s")
            seen[value] = i
    on_port: dict[tuple[int, int], int] = {}
    for i, vehicle in enumerate(vehicles):
        if vehicle.settings.target_sysid == vehicle.settings.own_sysid:
            raise ConfigError(
                file,
                f"vehicles[{i}].sysid" if fleet is not None else "vehicle.sysid",
                f"{vehicle.settings.target_sysid} is the gateway's own mavlink.system_id",
            )
        pair = (vehicle.local_port, vehicle.settings.target_sysid)
        if pair in on_port:
            raise ConfigError(
                file,
                f"vehicles[{i}].sysid",
                f"system {pair[1]} on UDP {pair[0]} is already vehicles[{on_port[pair]}]'s: vehicles sharing "
                "a port are told apart by system id",
            )
        on_port[pair] = i
    frame_key = _typed(file, m, "mocap", "frame_key", str, FRAME_KEY)
    for i, vehicle in enumerate(vehicles):
        if frame_key and not 1 <= len(vehicle.body.encode()) <= FRAME_NAME_BYTES:
            raise ConfigError(
                file,
                f"vehicles[{i}].body",
                f"{vehicle.body!r} does not fit a frame's {FRAME_NAME_BYTES}-byte body name; "
                'shorten it, or set mocap.frame_key = "" to take only per-body keys',
            )
    return GatewayProcessConfig(
        file=file,
        vehicles=vehicles,
        frame_key=frame_key,
        bind_host=_typed(file, ml, "mavlink", "bind_host", str, "127.0.0.1"),
        zenoh=zenoh_settings(file, z),
        autostart=_typed(file, mi, "mission", "autostart", bool, False),
        exit_when_landed=_typed(file, mi, "mission", "exit_when_landed", bool, False),
        service=_service(file, doc.get("service", {})),
        ownership=_ownership(file, doc.get("ownership", {})),
    )


def default_gateway_id() -> str:
    """The host's name as one key chunk (characters a key may not hold become '-')."""
    name = "".join(c if c.isascii() and (c.isalnum() or c in "-_.") else "-" for c in socket.gethostname())
    return name[:64] or "gateway"


def _ownership(file: str, table: object) -> OwnershipConfig:
    o = _known(file, table, "ownership", {"gateway_id", "settle_s", "grace_s"})
    gateway_id = _typed(file, o, "ownership", "gateway_id", str, default_gateway_id())
    if not valid_gateway_id(gateway_id):
        raise ConfigError(
            file, "ownership.gateway_id", f"must be 1..64 letters, digits, '-', '_' or '.', got {gateway_id!r}"
        )
    default = OwnershipSettings()
    settle = _typed(file, o, "ownership", "settle_s", float, default.settle_s)
    grace = _typed(file, o, "ownership", "grace_s", float, default.grace_s)
    for name, value in (("settle_s", settle), ("grace_s", grace)):
        if not 0.0 <= value <= 2.0:
            raise ConfigError(file, f"ownership.{name}", f"must lie in 0..2 s, got {value}")
    return OwnershipConfig(gateway_id, OwnershipSettings(settle, grace))


LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def _service(file: str, table: object) -> ServiceSettings:
    s = _known(file, table, "service", {"log_level", "status_hz", "metrics_host", "metrics_port", "log_rotate_mb"})
    default = ServiceSettings()
    level = _typed(file, s, "service", "log_level", str, default.log_level).upper()
    if level not in LOG_LEVELS:
        raise ConfigError(file, "service.log_level", f"must be one of {', '.join(LOG_LEVELS)}, got {level!r}")
    status_hz = _typed(file, s, "service", "status_hz", float, default.status_hz)
    if not 0.5 <= status_hz <= 50.0:
        raise ConfigError(file, "service.status_hz", f"must lie in 0.5..50, got {status_hz}")
    port = _typed(file, s, "service", "metrics_port", int, default.metrics_port)
    if not 0 <= port <= 65535:
        raise ConfigError(file, "service.metrics_port", f"must be a TCP port (0: no endpoint), got {port}")
    rotate = _typed(file, s, "service", "log_rotate_mb", float, default.log_rotate_mb)
    if not 0.01 <= rotate <= 10_000:
        raise ConfigError(file, "service.log_rotate_mb", f"must lie in 0.01..10000, got {rotate}")
    host = _typed(file, s, "service", "metrics_host", str, default.metrics_host)
    return ServiceSettings(level, status_hz, host, port, rotate)


def describe(config: GatewayProcessConfig) -> dict[str, Any]:
    """The settings a config resolves to, for people (``--check-config``) and for SIGHUP's diff."""
    return {
        "file": config.file,
        "vehicles": [
            {
                "name": v.name,
                "sysid": v.settings.target_sysid,
                "udp": f"{config.bind_host}:{v.local_port}",
                "gateway_mavlink_id": [v.settings.own_sysid, v.settings.own_compid, v.settings.own_type],
                "pose_key": v.pose_key,
                "preset": v.settings.vehicle.name,
                "controller": v.settings.controller,
                "rate_hz": v.settings.tuning.rate_hz,
                "signing": v.settings.signing_key is not None,
                "role": v.role.value,
                "geofence_ned_m": [
                    v.settings.safety.geofence_min_ned_m.tolist(),
                    v.settings.safety.geofence_max_ned_m.tolist(),
                ],
            }
            for v in config.vehicles
        ],
        "zenoh": {
            "mode": config.zenoh.mode,
            "connect": list(config.zenoh.connect),
            "tls": config.zenoh.access.root_ca_certificate is not None,
            "user": config.zenoh.access.user,
            "lease_s": config.zenoh.lease_s,
        },
        "ownership": {
            "gateway_id": config.ownership.gateway_id,
            "settle_s": config.ownership.settings.settle_s,
            "grace_s": config.ownership.settings.grace_s,
        },
        "autostart": config.autostart,
        "exit_when_landed": config.exit_when_landed,
        "service": {
            "log_level": config.service.log_level,
            "status_hz": config.service.status_hz,
            "metrics": f"{config.service.metrics_host}:{config.service.metrics_port}"
            if config.service.metrics_port
            else None,
            "log_rotate_mb": config.service.log_rotate_mb,
        },
    }


def _vehicle(
    file: str,
    prefix: str,
    v: Mapping[str, object],
    index: int,
    c: Mapping[str, object],
    m: Mapping[str, object],
    ml: Mapping[str, object],
    mi: Mapping[str, object],
    fence: SafetySettings,
) -> VehicleConfig:
    """One vehicle from its own table ``v`` (at ``prefix``) over the shared sections."""

    def pick(name: str, shared: Mapping[str, object], section: str, kind: type, default: object) -> Any:
        if name in v:
            return _typed(file, v, prefix, name, kind, default)
        return _typed(file, shared, section, name, kind, default)

    preset_name = _typed(file, v, prefix, "preset", str, "iris")
    if preset_name not in shipped_vehicle_names():
        raise ConfigError(
            file, f"{prefix}.preset", f"no preset {preset_name!r}; shipped: {', '.join(shipped_vehicle_names())}"
        )

    def where(name: str, section: str) -> str:
        return f"{prefix}.{name}" if name in v else f"{section}.{name}"

    if prefix != "vehicle":
        for shared_only in ("body", "key"):
            if shared_only in m:
                raise ConfigError(file, f"mocap.{shared_only}", "a fleet sets body and key per [[vehicles]] entry")
    controller = pick("controller", c, "control", str, "mpc")
    if controller not in CONTROLLER_KINDS:
        choices = ", ".join(CONTROLLER_KINDS)
        raise ConfigError(file, where("controller", "control"), f"must be one of {choices}, got {controller!r}")
    tuning_name = _typed(file, c, "control", "tuning", str, "default")
    try:
        tuning = preset(tuning_name)
    except KeyError as err:
        raise ConfigError(file, "control.tuning", str(err).strip('"')) from None
    tuning = replace(tuning, rate_hz=_typed(file, c, "control", "rate_hz", float, tuning.rate_hz))
    max_tilt_deg = _typed(file, c, "control", "max_tilt_deg", float, math.degrees(tuning.max_tilt_rad))
    if not 5.0 <= max_tilt_deg <= 80.0:
        raise ConfigError(file, "control.max_tilt_deg", f"must lie in 5..80 degrees, got {max_tilt_deg}")
    tuning = replace(tuning, max_tilt_rad=math.radians(max_tilt_deg))
    origin = (
        _vector(file, v, prefix, "origin_ned_m", [0.0, 0.0, 0.0])
        if "origin_ned_m" in v
        else _vector(file, m, "mocap", "origin_ned_m", [0.0, 0.0, 0.0])
    )
    key_file = pick("signing_key_file", ml, "mavlink", str, "")
    where_key = where("signing_key_file", "mavlink")
    signing_key = _signing_key(file, where_key, Path(file).parent / key_file) if key_file else None
    unsigned_allowed = _message_ids(file, ml, "unsigned_allowed", ["RADIO_STATUS"])
    default_frame = _typed(file, m, "mocap", "default_frame", str, "z_up")
    if default_frame not in FRAME_IDS:
        raise ConfigError(file, "mocap.default_frame", f"must be one of {', '.join(FRAME_IDS)}, got {default_frame!r}")
    laps = _typed(file, mi, "mission", "laps", int, 2)
    altitude = _typed(file, mi, "mission", "altitude_m", float, 0.4)
    if not (1 <= laps <= 20 and 0.2 <= altitude <= 3.0):
        raise ConfigError(file, "mission", "laps must be 1..20 and altitude_m 0.2..3")
    uplink_rate = _typed(file, ml, "mavlink", "uplink_rate_hz", float, 0.0)
    if not 0.0 <= uplink_rate <= 1000.0:
        raise ConfigError(file, "mavlink.uplink_rate_hz", f"must lie in 0..1000 Hz (0: unlimited), got {uplink_rate}")
    name = _typed(file, v, prefix, "name", str, "vehicle1")
    # A fleet entry names its body after itself; the single form keeps [mocap] body (default vehicle1).
    body = _typed(file, v, prefix, "body", str, name) if prefix != "vehicle" else pick("body", m, "mocap", str, name)
    base_port = _typed(file, ml, "mavlink", "local_port", int, 14540)
    # Vehicles on one port share its socket, told apart by system id (gateway/io/daemon.py).
    local_port = _typed(file, v, prefix, "local_port", int, base_port + min(index, SITL_MAX_PORT_OFFSET))
    if not 1 <= local_port <= 65535:
        raise ConfigError(file, f"{prefix}.local_port", f"must be a UDP port 1..65535, got {local_port}")
    own_sysid, own_compid, own_type = _identity(file, ml)
    vision_hz, vision_frame = _vision(file, ml)
    autopilot = pick("autopilot", ml, "mavlink", str, "px4")
    if autopilot not in AUTOPILOTS:
        raise ConfigError(
            file, where("autopilot", "mavlink"), f"must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}"
        )
    sysid = _typed(file, v, prefix, "sysid", int, index + 1)
    if not 1 <= sysid <= 254:
        raise ConfigError(file, f"{prefix}.sysid", f"must be a MAVLink system id 1..254, got {sysid}")
    try:
        vehicle = shipped_vehicle(preset_name)
        settings = GatewaySettings(
            vehicle=vehicle,
            tuning=tuning,
            controller=controller,
            target_sysid=sysid,
            ingest=IngestSettings(
                shared_clock=_typed(file, m, "mocap", "shared_clock", bool, True),
                ros_time_stamps=_ros_stamps(file, m) == "ros_time",
                stale_after_s=_typed(file, m, "mocap", "stale_after_s", float, 0.05),
                default_frame_id=FRAME_IDS[default_frame],
            ),
            alignment=MocapAlignment(pick("yaw_offset_deg", m, "mocap", float, 0.0), origin),
            link_latency_s=_link_latency(file, ml),
            uplink_rate_hz=uplink_rate,
            safety=_own_fence(file, prefix, v, fence),
            mission_altitude_m=altitude,
            mission_laps=laps,
            mission_step_test=_typed(file, mi, "mission", "step_test", bool, True),
            signing_key=signing_key,
            unsigned_allowed=unsigned_allowed,
            trim_telemetry=_typed(file, ml, "mavlink", "trim_telemetry", bool, True),
            own_sysid=own_sysid,
            own_compid=own_compid,
            own_type=own_type,
            vision_hz=vision_hz,
            vision_frame=vision_frame,
            autopilot=AUTOPILOTS[autopilot],
        )
        if controller in ("mpc", "mpc-constrained"):
            checked = design(vehicle, tuning)  # refuse an unfit tuning now, not when the vehicle is in the air
        if controller == "mpc-constrained":
            try:
                ConstrainedMoves(checked, Limits.of(checked, tuning.max_tilt_rad), 1)
            except ValueError as err:
                raise ConfigError(file, "control.max_tilt_deg", str(err)) from None
    except TuningRejected as err:
        raise ConfigError(file, "control.tuning", str(err)) from None
    key = _typed(file, v, prefix, "key", str, "") or (
        _typed(file, m, "mocap", "key", str, f"mocap/{body}/pose") if prefix == "vehicle" else f"mocap/{body}/pose"
    )
    trusted = _typed(file, ml, "mavlink", "provisioning_link_trusted", bool, False)
    role = _typed(file, v, prefix, "role", str, Role.PRIMARY.value)
    if role not in tuple(Role):
        raise ConfigError(file, f"{prefix}.role", f"must be primary or standby, got {role!r}")
    return VehicleConfig(name, body, key, local_port, settings, trusted, Role(role))


MAV_TYPES = {"gcs": mav.MAV_TYPE_GCS, "onboard_controller": mav.MAV_TYPE_ONBOARD_CONTROLLER}
"""What the gateway's HEARTBEAT may call it: GCS (PX4 counts those for its data-link loss check,
NAV_DLL_ACT) or an onboard controller (a companion computer's type; then it does not count)."""


def _ros_stamps(file: str, m: Mapping[str, object]) -> str:
    """``[mocap] ros_stamps``: "ros_time" (the default: ROS headers carry the wall clock's epoch) or
    "monotonic" (a publisher that stamps ROS forms with the shared monotonic clock)."""
    value = _typed(file, m, "mocap", "ros_stamps", str, "ros_time")
    if value not in ("ros_time", "monotonic"):
        raise ConfigError(file, "mocap.ros_stamps", f'must be "ros_time" or "monotonic", got {value!r}')
    return str(value)


def _vision(file: str, ml: Mapping[str, object]) -> tuple[float, int]:
    """``[mavlink] vision_hz`` (0..100, default 30; 0: no external vision to the autopilot) and
    ``vision_frame`` ("local_frd", the default, or "local_ned")."""
    hz = _typed(file, ml, "mavlink", "vision_hz", float, 30.0)
    if not 0.0 <= hz <= 100.0:
        raise ConfigError(file, "mavlink.vision_hz", f"must lie in 0..100 Hz (0: off; PX4 asks for 30-50), got {hz}")
    frame = _typed(file, ml, "mavlink", "vision_frame", str, "local_frd")
    if frame not in VISION_FRAMES:
        raise ConfigError(file, "mavlink.vision_frame", f"must be one of {', '.join(VISION_FRAMES)}, got {frame!r}")
    return hz, VISION_FRAMES[frame]


def _identity(file: str, ml: Mapping[str, object]) -> tuple[int, int, int]:
    """``[mavlink] system_id`` (1..254, default 200), ``component_id`` (1..255, default 191,
    MAV_COMP_ID_ONBOARD_COMPUTER) and ``mav_type`` (a MAV_TYPES name, default "gcs")."""
    sysid = _typed(file, ml, "mavlink", "system_id", int, GATEWAY_SYSID)
    if not 1 <= sysid <= 254:
        raise ConfigError(file, "mavlink.system_id", f"must be 1..254 (255 is a ground station's), got {sysid}")
    compid = _typed(file, ml, "mavlink", "component_id", int, GATEWAY_COMPID)
    if not 1 <= compid <= 255:
        raise ConfigError(file, "mavlink.component_id", f"must be 1..255, got {compid}")
    kind = _typed(file, ml, "mavlink", "mav_type", str, "gcs")
    if kind not in MAV_TYPES:
        raise ConfigError(file, "mavlink.mav_type", f"must be one of {', '.join(MAV_TYPES)}, got {kind!r}")
    return sysid, compid, MAV_TYPES[kind]


def _safety(file: str, sa: Mapping[str, object]) -> SafetySettings:
    """[safety]: the fence (its floor no lower than the ground, NED z = 0) and the command margins."""
    default = SafetySettings()
    low = _vector(file, sa, "safety", "geofence_min_ned_m", default.geofence_min_ned_m.tolist())
    high = _vector(file, sa, "safety", "geofence_max_ned_m", default.geofence_max_ned_m.tolist())
    if not np.all(low < high):
        raise ConfigError(file, "safety", f"geofence_min_ned_m {low} must lie below geofence_max_ned_m {high}")
    if high[2] > 0.0:
        raise ConfigError(file, "safety.geofence_max_ned_m", f"z {high[2]} lies below the ground (NED z = 0)")
    margins = {}
    for name, lo, hi in (
        ("min_height_m", 0.0, 5.0),
        ("stopping_margin_m", 0.0, 5.0),
        ("max_deceleration_m_s2", 0.1, 50.0),
    ):
        value = _typed(file, sa, "safety", name, float, getattr(default, name))
        if not lo <= value <= hi:
            raise ConfigError(file, f"safety.{name}", f"must lie in {lo:g}..{hi:g}, got {value}")
        margins[name] = value
    return SafetySettings(low, high, **margins)


def _own_fence(file: str, prefix: str, v: Mapping[str, object], fence: SafetySettings) -> SafetySettings:
    """The shared fence, or this vehicle's own corners where its table gives them (checked as
    [safety]'s are: below each other, the floor no lower than the ground)."""
    if "geofence_min_ned_m" not in v and "geofence_max_ned_m" not in v:
        return fence
    low = _vector(file, v, prefix, "geofence_min_ned_m", fence.geofence_min_ned_m.tolist())
    high = _vector(file, v, prefix, "geofence_max_ned_m", fence.geofence_max_ned_m.tolist())
    if not np.all(low < high):
        raise ConfigError(file, prefix, f"geofence_min_ned_m {low} must lie below geofence_max_ned_m {high}")
    if high[2] > 0.0:
        raise ConfigError(file, f"{prefix}.geofence_max_ned_m", f"z {high[2]} lies below the ground (NED z = 0)")
    return replace(fence, geofence_min_ned_m=low, geofence_max_ned_m=high)


def _vector(file: str, table: Mapping[str, object], prefix: str, name: str, default: list[float]) -> np.ndarray:
    value = _typed(file, table, prefix, name, list, default)
    if len(value) != 3 or not all(
        isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in value
    ):
        raise ConfigError(
            file, f"{prefix}.{name}", f"must be three numbers (m, NED); got {value!r}, not three finite numbers"
        )
    return np.array(value, dtype=float)


def zenoh_settings(file: str, z: Mapping[str, object]) -> ZenohSettings:
    """A ``[zenoh]`` table: mode, endpoints and the secure profile's keys (paths relative to the file)."""
    mode = _typed(file, z, "zenoh", "mode", str, "client")
    if mode not in ("peer", "client"):
        raise ConfigError(file, "zenoh.mode", f"must be peer or client, got {mode!r}")
    connect = tuple(_typed(file, z, "zenoh", "connect", list, ["tcp/127.0.0.1:7447"]))
    if not all(isinstance(e, str) for e in connect):
        raise ConfigError(file, "zenoh.connect", f"must be a list of endpoint strings, got {list(connect)!r}")
    here = Path(file).parent

    def secret(path: str) -> str:
        return _private_file(file, "zenoh.password_file", Path(path)).decode(errors="replace")

    try:
        access = access_from_table(z, connect, lambda p: str(here / p), secret)
    except AccessError as err:
        raise ConfigError(file, f"zenoh.{err.key}", err.rule) from None
    for key, path in (
        ("root_ca_certificate", access.root_ca_certificate),
        ("certificate", access.certificate),
        ("private_key", access.private_key),
    ):
        if path is not None and not Path(path).is_file():
            raise ConfigError(file, f"zenoh.{key}", f"{path} does not exist (make certs makes a local set)")
    if access.private_key is not None:
        _private_file(file, "zenoh.private_key", Path(access.private_key))
    lease_s = _typed(file, z, "zenoh", "lease_s", float, None)
    if lease_s is not None and not 0.1 <= lease_s <= 60.0:
        raise ConfigError(file, "zenoh.lease_s", f"must lie in 0.1..60 s, got {lease_s}")
    return ZenohSettings(mode, connect, _typed(file, z, "zenoh", "multicast_scouting", bool, False), access, lease_s)


def _private_file(file: str, key: str, path: Path) -> bytes:
    """A secret's bytes; refused if it cannot be read or group or others may read it."""
    try:
        mode = path.stat().st_mode
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(file, key, f"{path} cannot be read: {err.strerror}") from None
    if mode & 0o077:
        raise ConfigError(file, key, f"{path} is open to group or others (mode {mode & 0o777:o}): chmod 600 it")
    return data


def _signing_key(file: str, key: str, path: Path) -> bytes:
    """A key file in PX4's layout (mhg_common.mavlink_signing); refused if others may read it."""
    data = _private_file(file, key, path)
    try:
        secret, _ = parse_key_file(data)
    except ValueError as err:
        raise ConfigError(file, key, f"{path}: {err}") from None
    return secret


def _message_ids(file: str, table: Mapping[str, object], name: str, default: list[str]) -> frozenset[int]:
    """MAVLink message names (RADIO_STATUS) as ids; an unknown name is refused."""
    names = _typed(file, table, "mavlink", name, list, default)
    ids = set()
    for entry in names:
        msg_id = getattr(mav, f"MAVLINK_MSG_ID_{entry}", None) if isinstance(entry, str) else None
        if not isinstance(msg_id, int):
            raise ConfigError(file, f"mavlink.{name}", f"{entry!r} is not a MAVLink message name (e.g. RADIO_STATUS)")
        ids.add(msg_id)
    return frozenset(ids)


def _link_latency(file: str, table: Mapping[str, object]) -> float | None:
    """``[mavlink] link_latency_s``: seconds in [0, 0.25], or "auto" (the default: TIMESYNC-measured)."""
    value = table.get("link_latency_s", "auto")
    if value == "auto":
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 0.25:
        raise ConfigError(file, "mavlink.link_latency_s", f'must be seconds in [0, 0.25] or "auto", got {value!r}')
    return float(value)


def load_gateway_config(path: Path) -> GatewayProcessConfig:
    """Read and validate a gateway config file."""
    return gateway_from_document(_read_toml(path), str(path))
