"""Waits on what a process writes, for the system tests (instead of fixed sleeps)."""

from __future__ import annotations

import time
from pathlib import Path


def wait_for_line(path: Path, text: str, timeout_s: float) -> bool:
    """Whether ``text`` appears in the file at ``path`` (a process's log) within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return True
        time.sleep(0.05)
    return False
