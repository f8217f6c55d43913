"""Open a Zenoh session from the config's [zenoh] section (the only place mocap builds one)."""

from __future__ import annotations

import json

import zenoh

from mocap.config import ZenohSettings


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """A zenoh.Config for these settings; multicast scouting stays off unless enabled."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.mode))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    if settings.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    if settings.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open the session (raises zenoh.ZError when the endpoints are unusable)."""
    return zenoh.open(zenoh_config(settings))
