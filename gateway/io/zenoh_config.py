"""The gateway's one place that builds a Zenoh config (multicast scouting off unless asked for)."""

from __future__ import annotations

import json
from collections.abc import Sequence

import zenoh


def zenoh_config(mode: str, connect: Sequence[str], multicast_scouting: bool = False) -> zenoh.Config:
    """A zenoh.Config in ``mode`` (peer or client) joining ``connect``."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return config
