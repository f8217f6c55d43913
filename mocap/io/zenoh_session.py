"""Open a Zenoh session from the config's [zenoh] section (the only place mocap builds one)."""

from __future__ import annotations

import zenoh

from mhg_common.zenoh_access import zenoh_entries
from mocap.config import ZenohSettings


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """A zenoh.Config for these settings (mhg_common.zenoh_access: multicast scouting off unless enabled)."""
    config = zenoh.Config()
    entries = zenoh_entries(
        settings.mode, settings.connect, settings.listen, settings.multicast_scouting, settings.access
    )
    for key, value in entries:
        config.insert_json5(key, value)
    return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open the session (raises zenoh.ZError when the endpoints are unusable)."""
    return zenoh.open(zenoh_config(settings))
