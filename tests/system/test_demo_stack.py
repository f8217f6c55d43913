"""`make demo`'s stack as real processes on loopback: the mission completes and the summary holds
what the README promises. On free ports (``--free-ports``), so it runs beside a ``make demo``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from stack.launch import ROOT


def _fly_demo(tmp_path: Path, *flags: str) -> dict[str, Any]:
    """python -m stack.demo on free ports (and ``flags``); its summary.json, once it exited 0."""
    result = subprocess.run(
        [sys.executable, "-m", "stack.demo", "--runs", str(tmp_path), "--free-ports", *flags],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    summary: dict[str, Any] = json.loads((tmp_path / "latest" / "summary.json").read_text())
    assert summary["mission_completed"] is True
    return summary


@pytest.mark.slow
def test_demo_mission_completes_with_a_truthful_summary(tmp_path: Path) -> None:
    summary = _fly_demo(tmp_path)
    phases = summary["phases"]
    assert {"takeoff", "hover", "step", "figure8", "land"} <= set(phases)
    for row in phases.values():
        assert set(row) == {"rms_m", "max_m", "samples"} and row["samples"] > 0
    assert phases["figure8"]["rms_m"] < 0.02  # against the simulator's ground truth
    assert 0 < summary["setpoints_delivered"] < summary["setpoints_sent"]  # the radio drops some
    # Latency is a figure for bench/latency.py, not a verdict: a busy CI host once gave p99 300 ms.
    assert 0 < summary["latency_ms"]["p50"] <= summary["latency_ms"]["p99"]
    assert (tmp_path / "latest" / "flight.jsonl").exists()
    assert (tmp_path / "latest" / "fig4.png").exists()
    assert not any(summary["protections"].values())  # the plain profile: nothing on


@pytest.mark.slow
@pytest.mark.long_flight
def test_the_secure_demo_flies_with_every_protection_on(tmp_path: Path) -> None:
    summary = _fly_demo(tmp_path, "--secure")
    assert summary["protections"] == {
        "mavlink_signing_gateway": True,
        "mavlink_signing_vehicle": True,
        "zenoh_tls": True,
        "zenoh_client_certificates": True,
        "zenoh_user_password": True,
        "zenoh_acl": True,
    }
    assert summary["phases"]["figure8"]["rms_m"] < 0.02
    assert not [k for k in summary["gateway_link"] if k.startswith("signing_rejected")]


@pytest.mark.slow
@pytest.mark.long_flight
def test_the_demo_flies_an_arducopter_to_the_same_standard(tmp_path: Path) -> None:
    summary = _fly_demo(tmp_path, "--autopilot", "ardupilot")
    assert summary["phases"]["figure8"]["rms_m"] < 0.02
    link = summary["gateway_link"]
    assert link["param_confirmed:GUID_OPTIONS"] == 1 and link["param_confirmed:ATC_ANGLE_BOOST"] == 1
    assert (
        link["streams_requested"] == 2
    )  # ATTITUDE_QUATERNION and EXTENDED_SYS_STATE, which ArduCopter does not stream unasked
