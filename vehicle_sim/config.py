"""The vehicle_sim process's config tree (one TOML file), validated once at start.

Sections: [sim] (vehicles, preset, seed, estimator), [mavlink] (ports, GCS link, signing key
file), [link] (a profile from configs/links plus per-direction overrides), [disturbance]
(wind, gusts, truth-vs-nominal mass and thrust errors) and [zenoh] (where truth is published).
Errors name the file, the key and the rule.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from mhg_common.mavlink_signing import parse_key_file
from mhg_common.zenoh_access import ACCESS_KEYS, AccessError, ZenohAccess, access_from_table
from vehicle_sim.errors import SimConfigError
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import PRESETS_DIR, load_model
from vehicle_sim.sim import AUTOPILOTS, SimSettings, VehicleSpec

CONFIG_ROOT = PRESETS_DIR.parent
LINKS_DIR = CONFIG_ROOT / "links"
MAX_VEHICLES = 254
"""Vehicle i has MAVLink system id i + 1, and one MAVLink network has 254 of them (0 is broadcast,
255 by convention a ground station): the most one process can simulate with distinct ids."""


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """Where ground truth goes; ``enabled = false`` runs without Zenoh."""

    enabled: bool = True
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    truth_hz: float = 200.0
    access: ZenohAccess = field(default_factory=ZenohAccess)


@dataclass(frozen=True, slots=True, eq=False)
class SimProcessConfig:
    """The validated config: the vehicles, the simulation settings, and the process's own options."""

    file: str
    vehicles: tuple[VehicleSpec, ...]
    settings: SimSettings
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    bind_host: str = "127.0.0.1"
    realtime: bool = True
    behind_margin_s: float = 0.05
    """How late the real-time loop may wake before it reports falling behind real time."""
    metrics_host: str = "127.0.0.1"
    metrics_port: int = 0
    """The Prometheus endpoint (/metrics); 0: none."""


def _get(file: str, table: Mapping[str, Any], prefix: str, name: str, kind: type, default: Any) -> Any:
    if name not in table:
        return default
    value = table[name]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        raise SimConfigError(file, f"{prefix}.{name}", f"must be {kind.__name__}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise SimConfigError(file, f"{prefix}.{name}", f"must be finite, got {value!r}")
    return value


def _check_keys(file: str, table: Mapping[str, Any], prefix: str, known: set[str]) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise SimConfigError(file, f"{prefix}.{unknown[0]}" if prefix else unknown[0], "unknown key (a typo?)")


def load_link_profiles(name_or_path: str, relative_to: Path, config_file: str = "-") -> tuple[LinkProfile, LinkProfile]:
    """(uplink, downlink) of a named profile (configs/links/<name>.toml) or a profile file."""
    path = LINKS_DIR / f"{name_or_path}.toml"
    if not path.exists():
        path = relative_to / name_or_path
    file = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError:
        known = sorted(p.stem for p in LINKS_DIR.glob("*.toml"))
        raise SimConfigError(
            config_file, "link.profile", f"no profile {name_or_path!r} (nor file {path}); shipped: {', '.join(known)}"
        ) from None
    except tomllib.TOMLDecodeError as err:
        raise SimConfigError(file, "-", f"is not valid TOML: {err}") from None
    _check_keys(file, doc, "", {"uplink", "downlink"})
    return _profile(file, doc.get("uplink", {}), "uplink"), _profile(file, doc.get("downlink", {}), "downlink")


def _profile(file: str, table: Mapping[str, Any], key: str, base: LinkProfile | None = None) -> LinkProfile:
    try:
        profile = LinkProfile.from_table(dict(table))
    except (KeyError, ValueError, TypeError) as err:
        raise SimConfigError(file, key, str(err).strip('"')) from None
    if base is None:
        return profile
    overrides = {f.name: getattr(profile, f.name) for f in fields(LinkProfile) if f.name in table}
    merged = {f.name: getattr(base, f.name) for f in fields(LinkProfile)} | overrides
    return LinkProfile(**merged)


def parse_config(doc: Mapping[str, Any], file: str) -> SimProcessConfig:
    """Validate a parsed document."""
    _check_keys(file, doc, "", {"sim", "mavlink", "link", "disturbance", "zenoh", "params", "service"})
    here = Path(file).parent
    sim = doc.get("sim", {})
    _check_keys(
        file,
        sim,
        "sim",
        {
            "vehicles",
            "preset",
            "seed",
            "position_estimate",
            "autopilot",
            "rate_feedforward",
            "realtime",
            "spacing_m",
            "columns",
            "behind_margin_s",
        },
    )
    count = _get(file, sim, "sim", "vehicles", int, 1)
    if not 1 <= count <= MAX_VEHICLES:
        raise SimConfigError(file, "sim.vehicles", f"must be 1..{MAX_VEHICLES}, got {count}")
    preset_name = _get(file, sim, "sim", "preset", str, "iris")
    preset_path = PRESETS_DIR / f"{preset_name}.toml"
    if not preset_path.exists():
        preset_path = here / preset_name
    if not preset_path.exists():
        known = sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))
        raise SimConfigError(file, "sim.preset", f"no preset {preset_name!r}; shipped: {', '.join(known)}")
    spacing = _get(file, sim, "sim", "spacing_m", float, 2.0)
    columns = _get(file, sim, "sim", "columns", int, count)
    if not 1 <= columns <= count:
        raise SimConfigError(file, "sim.columns", f"must be 1..{count} (the vehicles), got {columns}")

    dist = doc.get("disturbance", {})
    _check_keys(
        file,
        dist,
        "disturbance",
        {"wind_ned_m_s", "gust_std_m_s", "gust_time_constant_s", "mass_scale", "thrust_scale"},
    )
    wind = _get(file, dist, "disturbance", "wind_ned_m_s", list, [0.0, 0.0, 0.0])
    if len(wind) != 3 or not all(isinstance(c, int | float) and math.isfinite(c) for c in wind):
        raise SimConfigError(file, "disturbance.wind_ned_m_s", "must be three numbers (m/s, NED)")
    mass_scale = _get(file, dist, "disturbance", "mass_scale", float, 1.0)
    thrust_scale = _get(file, dist, "disturbance", "thrust_scale", float, 1.0)
    if not (0.5 <= mass_scale <= 2.0 and 0.5 <= thrust_scale <= 2.0):
        raise SimConfigError(file, "disturbance", "mass_scale and thrust_scale must lie in 0.5..2")
    model = load_model(preset_path).scaled(mass_scale, thrust_scale)

    ml = doc.get("mavlink", {})
    _check_keys(
        file,
        ml,
        "mavlink",
        {
            "offboard_port",
            "offboard_remote_port",
            "gcs_port",
            "gcs_remote_port",
            "gcs_link",
            "signing_key_file",
            "bind_host",
        },
    )
    offboard_port = _get(file, ml, "mavlink", "offboard_port", int, 14580)
    remote_port = _get(file, ml, "mavlink", "offboard_remote_port", int, 14540)
    gcs_link = _get(file, ml, "mavlink", "gcs_link", bool, True)
    gcs_port = _get(file, ml, "mavlink", "gcs_port", int, 18570)
    gcs_remote = _get(file, ml, "mavlink", "gcs_remote_port", int, 14550)
    bind_host = _get(file, ml, "mavlink", "bind_host", str, "127.0.0.1")
    key_file = _get(file, ml, "mavlink", "signing_key_file", str, "")
    key = _read_key(file, here / key_file) if key_file else None

    vehicles = []
    for i in range(count):
        vehicles.append(
            VehicleSpec(
                name=f"vehicle{i + 1}",
                model=model,
                start_ned_m=np.array([spacing * (i // columns), spacing * (i % columns), 0.0]),
                sysid=i + 1,
                offboard_local_port=offboard_port + i,
                offboard_remote=("127.0.0.1", remote_port + i if i <= 9 else remote_port + 9),
                gcs_local_port=gcs_port + i if gcs_link else None,
                gcs_remote=("127.0.0.1", gcs_remote) if gcs_link else None,
            )
        )

    link = doc.get("link", {})
    _check_keys(file, link, "link", {"profile", "uplink", "downlink"})
    uplink, downlink = load_link_profiles(_get(file, link, "link", "profile", str, "ideal"), here, file)
    uplink = _profile(file, link.get("uplink", {}), "link.uplink", uplink)
    downlink = _profile(file, link.get("downlink", {}), "link.downlink", downlink)

    autopilot = _get(file, sim, "sim", "autopilot", str, "px4")
    if autopilot not in AUTOPILOTS:
        raise SimConfigError(file, "sim.autopilot", f"must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    known_params = AUTOPILOTS[autopilot].default_params
    label = {"px4": "PX4", "ardupilot": "ArduCopter"}[autopilot]
    params = doc.get("params", {})
    for name, value in params.items():
        if name not in known_params:
            raise SimConfigError(
                file, f"params.{name}", f"unknown {label} parameter; known: {', '.join(sorted(known_params))}"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SimConfigError(file, f"params.{name}", f"must be a number, got {value!r}")

    z = doc.get("zenoh", {})
    _check_keys(
        file, z, "zenoh", {"enabled", "mode", "connect", "listen", "multicast_scouting", "truth_hz", *ACCESS_KEYS}
    )
    connect = tuple(_get(file, z, "zenoh", "connect", list, []))
    try:
        access = access_from_table(
            z, connect, lambda p: str(here / p), lambda p: _private(file, "zenoh.password_file", Path(p)).decode()
        )
    except AccessError as err:
        raise SimConfigError(file, f"zenoh.{err.key}", err.rule) from None
    mode = _get(file, z, "zenoh", "mode", str, "peer")
    if mode not in ("peer", "client"):
        raise SimConfigError(file, "zenoh.mode", f"must be peer or client, got {mode!r}")
    truth_hz = _get(file, z, "zenoh", "truth_hz", float, 200.0)
    if not 200.0 <= truth_hz <= 1000.0:
        raise SimConfigError(file, "zenoh.truth_hz", f"must lie in 200..1000, got {truth_hz}")
    zenoh = ZenohSettings(
        enabled=_get(file, z, "zenoh", "enabled", bool, True),
        mode=mode,
        connect=connect,
        listen=tuple(_get(file, z, "zenoh", "listen", list, [])),
        multicast_scouting=_get(file, z, "zenoh", "multicast_scouting", bool, False),
        truth_hz=truth_hz,
        access=access,
    )
    settings = SimSettings(
        uplink=uplink,
        downlink=downlink,
        wind_ned_m_s=np.array(wind, dtype=float),
        gust_std_m_s=_get(file, dist, "disturbance", "gust_std_m_s", float, 0.0),
        gust_time_constant_s=_get(file, dist, "disturbance", "gust_time_constant_s", float, 2.0),
        position_estimate=_get(file, sim, "sim", "position_estimate", bool, True),
        rate_feedforward=_get(file, sim, "sim", "rate_feedforward", bool, False),
        seed=_get(file, sim, "sim", "seed", int, 0),
        signing_key=key,
        params={k: float(v) for k, v in params.items()},
        autopilot=autopilot,
    )
    return SimProcessConfig(
        file,
        tuple(vehicles),
        settings,
        zenoh,
        bind_host,
        _get(file, sim, "sim", "realtime", bool, True),
        *_behind_and_metrics(file, sim, doc.get("service", {})),
    )


def _behind_and_metrics(file: str, sim: Mapping[str, Any], service: object) -> tuple[float, str, int]:
    margin = _get(file, sim, "sim", "behind_margin_s", float, 0.05)
    if not 0.001 <= margin <= 10.0:
        raise SimConfigError(file, "sim.behind_margin_s", f"must lie in 0.001..10 s, got {margin}")
    if not isinstance(service, Mapping):
        raise SimConfigError(file, "service", "must be a table")
    _check_keys(file, service, "service", {"metrics_host", "metrics_port"})
    port = _get(file, service, "service", "metrics_port", int, 0)
    if not 0 <= port <= 65535:
        raise SimConfigError(file, "service.metrics_port", f"must be a TCP port (0: no endpoint), got {port}")
    return margin, _get(file, service, "service", "metrics_host", str, "127.0.0.1"), port


def _private(file: str, key: str, path: Path) -> bytes:
    """A secret's bytes; refused if it cannot be read or group or others may read it."""
    try:
        mode = path.stat().st_mode
        data = path.read_bytes()
    except OSError as err:
        raise SimConfigError(file, key, f"{path} cannot be read: {err.strerror}") from None
    if mode & 0o077:
        raise SimConfigError(file, key, f"{path} is open to group or others (mode {mode & 0o777:o}): chmod 600 it")
    return data


def _read_key(file: str, path: Path) -> bytes:
    """PX4's key file (mhg_common.mavlink_signing: 32-byte key, uint64 LE timestamp); refused if
    group or others may read it (PX4 keeps it 0600 on the SD card)."""
    key = "mavlink.signing_key_file"
    data = _private(file, key, path)
    try:
        secret, _ = parse_key_file(data)
    except ValueError as err:
        raise SimConfigError(file, key, f"{path}: {err}") from None
    return secret


def load_config(path: Path | None) -> SimProcessConfig:
    """Read and validate a config file; None gives the defaults (one vehicle on PX4's ports)."""
    if path is None:
        return parse_config({}, "<defaults>")
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as err:
        raise SimConfigError(str(path), "-", f"cannot be read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise SimConfigError(str(path), "-", f"is not valid TOML: {err}") from None
    return parse_config(doc, str(path))
