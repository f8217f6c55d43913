"""Hostile MAVLink against a signed stack of real processes: a datagram forged without the key
(right identities, a timestamp a year ahead) sent mid-flight to each side changes nothing, and a
stray datagram does not divert the gateway's setpoints. The flight goes on and lands."""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.keygen import write_key_file
from mhg_common.mavlink_signing import timestamp_10us
from tests.support.one_vehicle_stack import Recorder, StackConfigs, fly

pytestmark = pytest.mark.slow
YEAR_10US = 365 * 24 * 3600 * 100_000


def _forged(sysid: int, compid: int, message: Any) -> bytes:
    codec = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    s = codec.signing
    s.secret_key, s.sign_outgoing, s.link_id = bytes(32 * [0x5A]), True, 0
    s.timestamp = timestamp_10us(time.time()) + YEAR_10US
    return bytes(message.pack(codec))


def test_forged_and_stray_datagrams_mid_flight_change_nothing(tmp_path: Path) -> None:
    write_key_file(tmp_path / "key.bin")
    signed = 'signing_key_file = "key.bin"'

    def attack(recorder: Recorder, mocap: Any, gateway: Any, configs: StackConfigs) -> list[str]:
        # The vehicle's identity to the gateway: an ARMED-less heartbeat in POSCTL would stop it.
        to_gateway = _forged(
            1,
            1,
            mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16, 4, 3
            ),
        )
        # The gateway's identity to the vehicle: a disarm-and-kill.
        kill = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        to_vehicle = _forged(200, 191, kill)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.sendto(b"stray datagram before anything else", ("127.0.0.1", configs.gateway_port))
            s.sendto(to_gateway, ("127.0.0.1", configs.gateway_port))
            s.sendto(to_vehicle, ("127.0.0.1", configs.vehicle_port))
        time.sleep(4.0)  # well past PX4's 1 s offboard-loss timeout and the gateway's 3 s vehicle timeout
        seen = [state for _, state in recorder.states]
        assert recorder.wait_for("landed", 120.0), (tmp_path / "gateway.log").read_text()
        return seen

    recorder, during = fly(tmp_path, attack, sim_mavlink=signed, gateway_mavlink=signed)
    assert during[-1] == "tracking" and "stopped" not in during, recorder.reasons
    states = [state for _, state in recorder.states]
    assert "stopped" not in states and states[-2:] == ["landing", "landed"], recorder.reasons
    assert "moved to" not in (tmp_path / "gateway.log").read_text()  # the stray datagram diverted nothing
