"""sd_notify: a datagram to $NOTIFY_SOCKET, nothing at all outside systemd."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from gateway.io.systemd import notify, watchdog_period_s


def test_notify_sends_one_datagram_to_the_socket_systemd_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "notify"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as listener:
        listener.bind(str(path))
        monkeypatch.setenv("NOTIFY_SOCKET", str(path))
        assert notify("READY=1")
        assert listener.recv(100) == b"READY=1"


def test_outside_systemd_nothing_is_sent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert notify("READY=1") is False
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    assert watchdog_period_s() == 2.0
    monkeypatch.setenv("WATCHDOG_USEC", "0")
    assert watchdog_period_s() is None
