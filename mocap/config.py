"""The mocap process's config tree (one TOML file), validated once at start.

Every error names the file, the key and the rule. Sections: [zenoh], [publish], [source],
[[bodies]] and one section per source kind ([sim], [replay], [sdk], [ros2]); see
configs/mocap/*.toml for commented examples.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from mhg_common.zenoh_access import ACCESS_KEYS, AccessError, ZenohAccess, access_from_table
from mocap.errors import MocapConfigError
from mocap.frame_wire import name_field
from mocap.frames import WorldFrame
from mocap.ros_out import ROS_AXES, ROS_STAMPS
from mocap.sim_source import SimSourceParams

SDK_KINDS = ("vicon", "optitrack", "qualisys", "vrpn", "mock")
SOURCE_KINDS = ("sim", "replay", "ros2", *SDK_KINDS)
FRAME_ENCODINGS = ("frame", "poses_ros2dds", "poses_rmw_zenoh")
"""One message per capture with every body: native on ``frame_key``, or NamedPoseArray on ``poses_topic``."""
BODY_ENCODINGS = ("native", "json", "ros2dds", "rmw_zenoh")
"""One message per body per capture, on mocap/<body>/pose or /<ros_topic_prefix>/<body>/pose."""
PUBLISH_ENCODINGS = (*FRAME_ENCODINGS, *BODY_ENCODINGS)


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How to join the Zenoh network. Multicast scouting is off unless asked for."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    access: ZenohAccess = field(default_factory=ZenohAccess)


@dataclass(frozen=True, slots=True)
class PublishSettings:
    """Which wire form to publish (docs/wire.md): whole frames (``FRAME_ENCODINGS``, the default)
    or one message per body (``BODY_ENCODINGS``; ROS 2 forms on /<ros_topic_prefix>/<body>/pose)."""

    encoding: str = "frame"
    frame_key: str = "mocap/frame"
    poses_topic: str = "/poses"
    ros_topic_prefix: str = "mocap"
    ros_domain_id: int = 0
    ros_frame_id: str = "world"
    """header.frame_id of the ROS forms."""
    ros_axes: str = "enu"
    """The ROS forms' axes (mocap.ros_out.ROS_AXES): REP 103 ENU/FLU, NED/FRD, or the source's."""
    ros_stamps: str = "ros_time"
    """The ROS forms' header.stamp: ROS time (epoch) or the capture clock (mocap.ros_out.ROS_STAMPS)."""
    ros_node_name: str = "mocap"
    """The node rmw_zenoh's graph shows publishing the rmw_zenoh forms."""
    stats_period_s: float = 1.0


@dataclass(frozen=True, slots=True)
class Body:
    """One tracked body: its published name, the simulator vehicle it shadows, its name at the source."""

    name: str
    vehicle: str
    source_name: str


@dataclass(frozen=True, slots=True)
class ReplaySettings:
    """A recorded log to play back."""

    path: Path = Path()
    speed: float = 1.0
    frame: WorldFrame = WorldFrame.Z_UP


@dataclass(frozen=True, slots=True)
class SdkSettings:
    """A real system through libmotioncapture, run in a child process (see io/sdk_bridge.py)."""

    hostname: str = "localhost"
    options: tuple[tuple[str, str], ...] = ()
    frame: WorldFrame = WorldFrame.Z_UP
    frame_timeout_s: float = 2.0
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 10.0


@dataclass(frozen=True, slots=True)
class Ros2Settings:
    """PoseStamped input from a ROS 2 system over Zenoh; each body's source_name is its topic."""

    convention: str = "ros2dds"
    domain_id: int = 0
    frame: WorldFrame = WorldFrame.Z_UP
    stamps: str = "ros_time"
    """The drivers' header.stamp: ROS time (epoch), as ROS nodes stamp, or this host's monotonic clock."""


@dataclass(frozen=True, slots=True)
class MocapConfig:
    """The whole validated config of one mocap process."""

    file: str
    source: str
    bodies: tuple[Body, ...]
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    publish: PublishSettings = field(default_factory=PublishSettings)
    sim: SimSourceParams = field(default_factory=SimSourceParams)
    seed: int = 0
    replay: ReplaySettings = field(default_factory=ReplaySettings)
    sdk: SdkSettings = field(default_factory=SdkSettings)
    ros2: Ros2Settings = field(default_factory=Ros2Settings)


class _Reader:
    """Typed access to one TOML table with errors that name file and key."""

    def __init__(self, file: str, table: Mapping[str, Any], prefix: str) -> None:
        self.file, self.table, self.prefix = file, table, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def get(self, name: str, kind: type | tuple[type, ...], default: Any, rule: str) -> Any:
        self.used.add(name)
        if name not in self.table:
            return default
        value = self.table[name]
        if isinstance(value, bool) and kind is not bool:
            raise MocapConfigError(self.file, self.key(name), rule)
        if kind is float and isinstance(value, int):
            value = float(value)
        if not isinstance(value, kind):
            raise MocapConfigError(self.file, self.key(name), f"{rule}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise MocapConfigError(self.file, self.key(name), f"{rule}, got {value!r}")
        return value

    def choice(self, name: str, options: tuple[str, ...], default: str) -> str:
        value = self.get(name, str, default, f"must be one of {', '.join(options)}")
        if value not in options:
            raise MocapConfigError(self.file, self.key(name), f"must be one of {', '.join(options)}, got {value!r}")
        return str(value)

    def frame(self, name: str, default: WorldFrame) -> WorldFrame:
        labels = tuple(f.label for f in WorldFrame)
        return WorldFrame.from_label(self.choice(name, labels, default.label))

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise MocapConfigError(self.file, self.key(unknown[0]), "unknown key (a typo?)")


def _table(file: str, doc: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    value = doc.get(name, {})
    if not isinstance(value, Mapping):
        raise MocapConfigError(file, name, "must be a table")
    return value


def _strings(reader: _Reader, name: str) -> tuple[str, ...]:
    values = reader.get(name, list, [], "must be a list of strings")
    if not all(isinstance(v, str) for v in values):
        raise MocapConfigError(reader.file, reader.key(name), "must be a list of strings")
    return tuple(values)


def _sim_params(file: str, table: Mapping[str, Any]) -> tuple[SimSourceParams, int]:
    reader = _Reader(file, table, "sim")
    defaults = SimSourceParams()
    seed = reader.get("seed", int, 0, "must be an integer")
    values: dict[str, Any] = {}
    for f in fields(SimSourceParams):
        if f.name == "frame":
            values["frame"] = reader.frame("frame", defaults.frame)
        elif f.name == "report_occluded":
            values[f.name] = reader.get(f.name, bool, getattr(defaults, f.name), "must be true or false")
        elif f.name == "clock_offset_ns":
            values[f.name] = reader.get(f.name, int, getattr(defaults, f.name), "must be an integer (ns)")
        else:
            values[f.name] = reader.get(f.name, float, getattr(defaults, f.name), "must be a number")
    reader.finish()
    try:
        return SimSourceParams(**values), seed
    except ValueError as err:
        name = str(err).split(" ", 1)[0]
        raise MocapConfigError(file, f"sim.{name}", str(err)) from None


def _secret(file: str, path: str) -> str:
    """A password file's text; refused if it cannot be read or group or others may read it."""
    try:
        mode = os.stat(path).st_mode
        text = Path(path).read_text()
    except OSError as err:
        raise MocapConfigError(file, "zenoh.password_file", f"{path} cannot be read: {err.strerror}") from None
    if mode & 0o077:
        raise MocapConfigError(file, "zenoh.password_file", f"{path} is open to group or others: chmod 600 it")
    return text


def parse_config(doc: Mapping[str, Any], file: str) -> MocapConfig:
    """Validate a parsed TOML document."""
    top = _Reader(file, doc, "")
    for section in ("zenoh", "publish", "source", "bodies", "sim", "replay", "sdk", "ros2"):
        top.used.add(section)
    top.finish()

    z = _Reader(file, _table(file, doc, "zenoh"), "zenoh")
    connect = _strings(z, "connect")
    z.used.update(ACCESS_KEYS)
    here = Path(file).parent
    try:
        access = access_from_table(z.table, connect, lambda p: str(here / p), lambda p: _secret(file, p))
    except AccessError as err:
        raise MocapConfigError(file, f"zenoh.{err.key}", err.rule) from None
    zenoh = ZenohSettings(
        mode=z.choice("mode", ("peer", "client"), "peer"),
        connect=connect,
        listen=_strings(z, "listen"),
        multicast_scouting=z.get("multicast_scouting", bool, False, "must be true or false"),
        access=access,
    )
    z.finish()

    p = _Reader(file, _table(file, doc, "publish"), "publish")
    publish = PublishSettings(
        encoding=p.choice("encoding", PUBLISH_ENCODINGS, "frame"),
        frame_key=p.get("frame_key", str, "mocap/frame", "must be a Zenoh key"),
        poses_topic=p.get("poses_topic", str, "/poses", "must be a ROS topic name"),
        ros_topic_prefix=p.get("ros_topic_prefix", str, "mocap", "must be a string"),
        ros_domain_id=p.get("ros_domain_id", int, 0, "must be an integer"),
        ros_frame_id=p.get("ros_frame_id", str, "world", "must be a string"),
        ros_axes=p.choice("ros_axes", ROS_AXES, "enu"),
        ros_stamps=p.choice("ros_stamps", ROS_STAMPS, "ros_time"),
        ros_node_name=p.get("ros_node_name", str, "mocap", "must be a ROS node name"),
        stats_period_s=p.get("stats_period_s", float, 1.0, "must be a number of seconds"),
    )
    p.finish()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", publish.ros_node_name):
        raise MocapConfigError(file, "publish.ros_node_name", f"must be a ROS node name, got {publish.ros_node_name!r}")
    if not publish.ros_frame_id:
        raise MocapConfigError(file, "publish.ros_frame_id", "must not be empty")

    s = _Reader(file, _table(file, doc, "source"), "source")
    kind = s.choice("kind", SOURCE_KINDS, "sim")
    s.finish()

    raw_bodies = doc.get("bodies", [])
    if not isinstance(raw_bodies, list) or not raw_bodies:
        raise MocapConfigError(file, "bodies", "at least one [[bodies]] table is required")
    bodies = []
    for i, raw in enumerate(raw_bodies):
        if not isinstance(raw, Mapping):
            raise MocapConfigError(file, f"bodies[{i}]", "must be a table")
        b = _Reader(file, raw, f"bodies[{i}]")
        name = b.get("name", str, "", "must be a non-empty string")
        if not name or any(c in name for c in "/*$?#@ "):
            raise MocapConfigError(
                file, b.key("name"), f"must be a non-empty name without / * $ ? # @ or spaces, got {name!r}"
            )
        bodies.append(
            Body(
                name,
                b.get("vehicle", str, name, "must be a string"),
                b.get("source_name", str, name, "must be a string"),
            )
        )
        b.finish()
    if len({body.name for body in bodies}) != len(bodies):
        raise MocapConfigError(file, "bodies", "body names must be unique")
    if publish.encoding == "frame":
        for i, body in enumerate(bodies):
            try:
                name_field(body.name)
            except ValueError as err:
                raise MocapConfigError(file, f"bodies[{i}].name", f"{err} (publish.encoding = 'frame')") from None

    sim, seed = _sim_params(file, _table(file, doc, "sim"))

    r = _Reader(file, _table(file, doc, "replay"), "replay")
    replay = ReplaySettings(
        path=(Path(file).parent / r.get("path", str, "", "must be a path")) if "path" in r.table else Path(),
        speed=r.get("speed", float, 1.0, "must be a positive number"),
        frame=r.frame("frame", WorldFrame.Z_UP),
    )
    r.finish()
    if kind == "replay" and replay.path == Path():
        raise MocapConfigError(file, "replay.path", "is required for source kind 'replay'")
    if not replay.speed > 0:
        raise MocapConfigError(file, "replay.speed", f"must be positive, got {replay.speed}")

    k = _Reader(file, _table(file, doc, "sdk"), "sdk")
    options = k.get("options", Mapping, {}, "must be a table of strings")
    sdk = SdkSettings(
        hostname=k.get("hostname", str, "localhost", "must be a host name or address"),
        options=tuple(sorted((str(a), str(v)) for a, v in options.items())),
        frame=k.frame("frame", WorldFrame.Z_UP),
        frame_timeout_s=k.get("frame_timeout_s", float, 2.0, "must be a number of seconds"),
        backoff_initial_s=k.get("backoff_initial_s", float, 0.5, "must be a number of seconds"),
        backoff_max_s=k.get("backoff_max_s", float, 10.0, "must be a number of seconds"),
    )
    k.finish()
    for name in ("frame_timeout_s", "backoff_initial_s", "backoff_max_s"):
        if not getattr(sdk, name) > 0:
            raise MocapConfigError(file, f"sdk.{name}", "must be positive")

    o = _Reader(file, _table(file, doc, "ros2"), "ros2")
    ros2 = Ros2Settings(
        convention=o.choice("convention", ("ros2dds", "rmw_zenoh"), "ros2dds"),
        domain_id=o.get("domain_id", int, 0, "must be an integer"),
        frame=o.frame("frame", WorldFrame.Z_UP),
        stamps=o.choice("stamps", ROS_STAMPS, "ros_time"),
    )
    o.finish()
    return MocapConfig(file, kind, tuple(bodies), zenoh, publish, sim, seed, replay, sdk, ros2)


def load_config(path: Path) -> MocapConfig:
    """Read and validate a config file."""
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except OSError as err:
        raise MocapConfigError(str(path), "-", f"cannot be read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise MocapConfigError(str(path), "-", f"is not valid TOML: {err}") from None
    return parse_config(doc, str(path))
