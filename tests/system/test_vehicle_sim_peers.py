"""vehicle_sim against real MAVLink peers, as separate processes on loopback.

MAVSDK (the mavsdk package: MAVSDK's C++ core) connects, sees a PX4, reads and writes integer and
float parameters, and flies its offboard examples' sequence: arm in the boot mode, an initial
setpoint, offboard start, attitude-rate flight (the vehicle climbs); when the setpoints stop the
vehicle leaves OFFBOARD on PX4's timing. MAVProxy (headless) sees mode and arm changes and
decodes the parameters; it recognises an ArduCopter (vehicle_sim's ArduPilot personality) with
its mode names, arming and C-cast parameters. Signing: a signed peer
is obeyed, an unsigned or wrongly signed one ignored.
"""

from __future__ import annotations

import asyncio
import math
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from stack.launch import free_udp_ports, started
from tests.support.mavproxy import mavproxy

pytestmark = pytest.mark.slow
OFFBOARD_MODE = 6 << 16


def _sim_config(tmp_path: Path, ports: list[int], extra: str = "", vehicles: int = 1) -> Path:
    offboard, remote, gcs, gcs_remote = ports
    path = tmp_path / "sim.toml"
    path.write_text(
        f"""
[sim]
vehicles = {vehicles}
[mavlink]
offboard_port = {offboard}
offboard_remote_port = {remote}
gcs_port = {gcs}
gcs_remote_port = {gcs_remote}
{extra}
[zenoh]
enabled = false
"""
    )
    return path


class _HeartbeatLog:
    """Heartbeats of system 1 on a link, stamped on arrival by a thread that reads all the time."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.beats: list[tuple[float, Any]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if msg is not None and msg.get_srcSystem() == 1:
                self.beats.append((time.monotonic(), msg))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


async def _known_position(telemetry: Any) -> Any:
    """MAVSDK's position once it has one from the vehicle: before the first LOCAL_POSITION_NED its
    telemetry holds NaN. A first read racing the stream's first frame failed this test in 10 of
    15 runs on 2026-12-24, on 693ed54 as on the commits after it."""
    for _ in range(40):
        reading = await telemetry.position_velocity_ned()
        if math.isfinite(reading.position.down_m):
            return reading
        await asyncio.sleep(0.05)
    raise AssertionError("MAVSDK had no position from the vehicle within 2 s")


def test_mavsdk_flies_offboard_rates_and_px4_fails_safe_when_it_stops(tmp_path: Path) -> None:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk  # noqa: PLC0415 - loads the C++ core
    from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: PLC0415
    from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: PLC0415
    from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: PLC0415
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: PLC0415
    from mavsdk.plugins.offboard import AttitudeRate  # noqa: PLC0415

    ports = free_udp_ports(4)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[3]}", source_system=200, source_component=190)

    async def fly() -> dict[str, Any]:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{ports[1]}")
            system = await mavsdk.first_autopilot(timeout_s=15.0)
            assert system is not None
            result: dict[str, Any] = {"autopilot": await system.autopilot_type()}
            action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
            param = ParamAsync(system)
            result["NAV_RCL_ACT"] = await param.get_param_int("NAV_RCL_ACT")
            result["COM_OF_LOSS_T"] = await param.get_param_float("COM_OF_LOSS_T")
            await param.set_param_int("COM_OBL_RC_ACT", 5)  # Hold on offboard loss; read back below
            result["COM_OBL_RC_ACT"] = await param.get_param_int("COM_OBL_RC_ACT")
            # MAVSDK's offboard examples: arm in the boot mode, an initial setpoint, then start.
            await action.arm()
            await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.3))
            await offboard.start()
            await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.8))
            start = await _known_position(telemetry)
            await asyncio.sleep(3.0)
            end = await telemetry.position_velocity_ned()
            result["climb_m"] = start.position.down_m - end.position.down_m
            result["mode"] = await telemetry.flight_mode()
            result["armed"] = await telemetry.armed()
            result["closing_at"] = time.monotonic()  # leaving the context stops MAVSDK and its stream
        result["closed_at"] = time.monotonic()
        return result

    with started(["-m", "vehicle_sim", "--config", str(_sim_config(tmp_path, ports))], tmp_path / "sim.log") as sim:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # become the GCS link's partner
        listener = _HeartbeatLog(gcs)
        try:
            result = asyncio.run(asyncio.wait_for(fly(), 60.0))
            time.sleep(3.0)
        finally:
            listener.close()
            gcs.close()
        assert sim.poll() is None, (tmp_path / "sim.log").read_text()
    beats = [(t, hb) for t, hb in listener.beats if t > result["closing_at"]]
    assert result["autopilot"] == Autopilot.PX4
    assert (result["NAV_RCL_ACT"], result["COM_OBL_RC_ACT"]) == (2, 5)  # byte-wise INT32 both ways
    assert result["COM_OF_LOSS_T"] == 1.0
    assert result["armed"] is True and int(result["mode"]) == 7  # FlightMode.OFFBOARD
    assert result["climb_m"] > 1.0
    left = [t for t, hb in beats if hb.custom_mode != OFFBOARD_MODE]
    assert left, "the vehicle stayed in OFFBOARD"
    # The stream stops somewhere while MAVSDK shuts down; PX4 then needs COM_OF_LOSS_T = 1 s, and
    # the next 1 Hz heartbeat reports it.
    earliest, latest = result["closing_at"] + 1.0 - 0.1, result["closed_at"] + 1.0 + 1.1
    assert earliest < left[0] < latest, (left[0] - result["closing_at"], result["closed_at"] - result["closing_at"])
    assert beats[-1][1].system_status == 5  # CRITICAL: failsafe active


@contextmanager
def _mavproxy(tmp_path: Path, port: int, *options: str) -> Iterator[None]:
    """MAVProxy headless on the GCS link."""
    with mavproxy(tmp_path, f"udpin:127.0.0.1:{port}", *options):
        yield


def test_mavproxy_sees_mode_and_arm_changes_and_round_trips_a_parameter(tmp_path: Path) -> None:
    ports = free_udp_ports(4)
    # MAVProxy sets the INT32 parameter once it has downloaded the list (4 s in), byte-wise as it
    # does for every PX4, with the type it learnt; the vehicle's echo proves the round trip.
    with (
        started(["-m", "vehicle_sim", "--config", str(_sim_config(tmp_path, ports))], tmp_path / "sim.log"),
        _mavproxy(tmp_path, ports[3], "--cmd=repeat add 4 param set COM_OBL_RC_ACT 5"),
    ):
        peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[1]}", source_system=245, source_component=190)
        try:
            assert peer.wait_heartbeat(timeout=10) is not None
            peer.mav.heartbeat_send(6, 8, 0, 0, 0)
            time.sleep(3.0)
            peer.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            for _ in range(30):
                peer.mav.set_attitude_target_send(0, 1, 1, 128, [0.0] * 4, 0, 0, 0, 0.3)
                time.sleep(0.05)
            peer.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            for _ in range(30):
                peer.mav.set_attitude_target_send(0, 1, 1, 128, [0.0] * 4, 0, 0, 0, 0.3)
                time.sleep(0.05)
            time.sleep(2.0)
        finally:
            peer.close()
    log = tmp_path / "mavproxy.log"
    text = log.read_text(errors="replace")
    assert "online system 1" in text, text
    assert "Mode OFFBOARD" in text and "ARMED" in text, text
    # MAVProxy fetches the parameters (trying FTP first, NAK'd at once) and saves what it decoded.
    saved = dict(line.split() for line in (tmp_path / "mav.parm").read_text().splitlines() if line.strip())
    assert saved["NAV_RCL_ACT"] == "2" and saved["COM_OBL_RC_ACT"] == "0" and saved["MAV_SYS_ID"] == "1", saved
    assert float(saved["COM_OF_LOSS_T"]) == 1.0
    echoes = []
    tlog = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"))
    try:
        while (message := tlog.recv_match(type="PARAM_VALUE")) is not None:
            if message.param_id == "COM_OBL_RC_ACT" and message.get_srcSystem() == 1:
                echoes.append(struct.unpack("<i", struct.pack("<f", message.param_value))[0])
    finally:
        tlog.close()
    assert echoes[0] == 0 and 5 in echoes, echoes  # read 0, set 5, echoed 5


def test_mavproxy_recognises_an_arducopter_and_its_modes_arming_and_parameters(tmp_path: Path) -> None:
    ports = free_udp_ports(4)
    config = _sim_config(tmp_path, ports, extra="[params]\nARMING_CHECK = 0")
    config.write_text(config.read_text().replace("[sim]\n", '[sim]\nautopilot = "ardupilot"\n', 1))
    with started(["-m", "vehicle_sim", "--config", str(config)], tmp_path / "sim.log"), _mavproxy(tmp_path, ports[3]):
        peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[1]}", source_system=245, source_component=190)
        try:
            beat = peer.wait_heartbeat(timeout=10)
            assert beat is not None and beat.autopilot == 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
            peer.mav.heartbeat_send(6, 8, 0, 0, 0)
            time.sleep(3.0)
            peer.mav.command_long_send(1, 1, 176, 0, 1, 20, 0, 0, 0, 0, 0)  # GUIDED_NOGPS
            time.sleep(1.5)
            peer.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            time.sleep(3.0)
        finally:
            peer.close()
    log = tmp_path / "mavproxy.log"
    text = log.read_text(errors="replace")
    # ArduCopter's mode names come from MAVProxy's own ArduCopter table (mavutil.mode_mapping_acm).
    assert "online system 1" in text and "Mode STABILIZE" in text, text
    assert "Mode GUIDED_NOGPS" in text and "ARMED" in text, text
    saved = dict(line.split() for line in (tmp_path / "mav.parm").read_text().splitlines() if line.strip())
    assert float(saved["WPNAV_SPEED_UP"]) == 250.0 and float(saved["SYSID_MYGCS"]) == 255.0  # C-cast
    assert float(saved["ARMING_CHECK"]) == 0.0


def _signed(conn: Any, key: bytes) -> None:
    conn.setup_signing(key, sign_outgoing=True)


def test_signed_peer_is_obeyed_unsigned_and_wrong_key_are_ignored(tmp_path: Path) -> None:
    key = bytes(range(1, 33))
    (tmp_path / "key.bin").write_bytes(key + (0).to_bytes(8, "little"))
    (tmp_path / "key.bin").chmod(0o600)
    ports = free_udp_ports(4)
    config = _sim_config(tmp_path, ports, extra='signing_key_file = "key.bin"')
    with started(["-m", "vehicle_sim", "--config", str(config)], tmp_path / "sim.log"):
        peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[1]}", source_system=245, source_component=190)
        _signed(peer, key)
        assert peer.wait_heartbeat(timeout=10) is not None

        def ack_for(conn: Any, mode: int) -> Any:
            conn.mav.command_long_send(1, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0)
            return conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5)

        unsigned_ack = None
        peer.mav.signing.sign_outgoing = False
        unsigned_ack = ack_for(peer, 4)
        _signed(peer, bytes(32 * [9]))
        wrong_ack = ack_for(peer, 4)
        _signed(peer, key)
        good_ack = ack_for(peer, 6)
        beat = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        peer.close()
    assert unsigned_ack is None and wrong_ack is None
    assert good_ack is not None and good_ack.result == 0
    assert beat is not None


def test_two_vehicles_in_one_process_on_consecutive_ports(tmp_path: Path) -> None:
    base = free_udp_ports(1)[0]
    remote = free_udp_ports(1)[0]
    while remote + 1 == base or remote == base + 1:
        remote = free_udp_ports(1)[0]
    path = tmp_path / "sim.toml"
    mavlink = f"offboard_port = {base}\noffboard_remote_port = {remote}\ngcs_link = false\n"
    path.write_text(f"[sim]\nvehicles = 2\n[mavlink]\n{mavlink}[zenoh]\nenabled = false\n")
    with started(["-m", "vehicle_sim", "--config", str(path)], tmp_path / "sim.log"):
        seen = {}
        for i in range(2):
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{remote + i}", source_system=245, source_component=190)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None
            seen[i] = hb.get_srcSystem()
            conn.close()
    assert seen == {0: 1, 1: 2}
