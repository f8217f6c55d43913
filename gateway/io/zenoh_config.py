"""The gateway's one place that builds a Zenoh config, from its ``[zenoh]`` settings."""

from __future__ import annotations

import zenoh

from gateway.config import ZenohSettings
from mhg_common.zenoh_access import zenoh_entries


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """A zenoh.Config for these settings (mhg_common.zenoh_access: multicast scouting off unless asked for)."""
    config = zenoh.Config()
    for key, value in zenoh_entries(
        settings.mode, settings.connect, (), settings.multicast_scouting, settings.access, settings.lease_s
    ):
        config.insert_json5(key, value)
    return config
