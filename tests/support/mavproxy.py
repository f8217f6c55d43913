"""MAVProxy headless as a test's real peer (stack/shared_fleet.py runs it); the test is skipped,
naming what is missing, where MAVProxy is not installed."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from stack import shared_fleet


def require_mavproxy() -> None:
    """Skip the calling test where MAVProxy is not installed."""
    if shared_fleet.mavproxy_executable() is None:
        pytest.skip("MAVProxy (mavproxy.py) is not installed in this environment")


@contextmanager
def mavproxy(tmp_path: Path, master: str, *options: str) -> Iterator[subprocess.Popen[bytes]]:
    """stack.shared_fleet.mavproxy, or a skip where MAVProxy is missing."""
    require_mavproxy()
    with shared_fleet.mavproxy(tmp_path, master, *options) as proxy:
        yield proxy
