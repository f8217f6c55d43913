"""The gateway core flies the paper's mission against vehicle_sim and the simulated mocap, joined in
memory on a virtual clock: figure-8 at 16 Hz with 20% setpoint loss and 20 ms latency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.autopilots import PX4
from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.mavlink_session import VEHICLE_TIMEOUT_S
from gateway.supervisor import State
from stack.in_memory import StackInMemory, stack
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec


def _stack(loss: float, latency_s: float, trim_telemetry: bool = True) -> StackInMemory:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(uplink=LinkProfile(loss=loss, latency_s=latency_s), seed=2), 0.0)
    settings = GatewaySettings(
        shipped_vehicle("iris"), default_tuning(), link_latency_s=latency_s, trim_telemetry=trim_telemetry
    )
    return stack(settings, sim)


@pytest.mark.slow
def test_paper_mission_with_20_percent_loss_tracks_the_figure_eight_within_2_cm() -> None:
    s = _stack(loss=0.2, latency_s=0.02)
    s.run(2.0)
    assert s.gateway.supervisor.state is State.CONNECTED
    s.command("start")
    while s.t < 100.0 and s.gateway.supervisor.state not in (State.LANDED, State.STOPPED):
        s.run(1.0)
    final: State = s.gateway.supervisor.state
    assert final is State.LANDED, s.gateway.supervisor.transitions
    errors = s.errors_by_phase()
    rms = float(np.sqrt(np.mean(errors["figure8"] ** 2)))
    assert rms <= 0.02, f"figure-8 RMS {rms * 1000:.1f} mm"
    assert all(float(np.max(e)) < 0.15 for e in errors.values())
    assert s.sim.vehicles[0].uplink.counters["dropped_loss"] > 0.15 * s.sim.vehicles[0].uplink.counters["offered"]


@pytest.mark.slow
def test_mocap_cut_mid_flight_ends_in_a_level_descent() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("start")
    s.run(12.0)  # hovering at the step by now
    cut = s.t
    s.mocap_blackout = (cut, cut + 30.0)
    tilts = []
    for _ in range(120):
        s.run(0.05)
        q = s.sim.truth(0).q_wxyz
        tilts.append(2 * np.arcsin(min(1.0, float(np.linalg.norm(q[1:3])))))  # angle of the thrust axis from vertical
    states = [to for _, _, to, _ in s.gateway.supervisor.transitions]
    assert State.DESCENDING in states and s.gateway.supervisor.state is State.LANDED
    assert s.gateway.counters["ticks_on_timer"] > 5 * 16  # no poses: the core's timer ran the ticks
    assert max(tilts) < 0.3, f"tilted {max(tilts):.2f} rad on the way down"  # level, never a flip
    assert s.sim.truth(0).landed


@pytest.mark.slow
def test_hold_then_goto_then_circle_on_command() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("takeoff")
    s.run(10.0)
    s.command("hold")
    s.run(1.0)
    held: State = s.gateway.supervisor.state
    assert held is State.HOLD
    target = [0.5, 0.5, -0.8]
    s.command("goto", {"position_ned_m": target, "speed_m_s": 0.5})
    s.run(6.0)
    moving: State = s.gateway.supervisor.state
    assert moving is State.TRACKING
    assert np.linalg.norm(s.sim.truth(0).position_ned_m - np.array(target)) < 0.03
    s.command("trajectory", {"name": "circle", "laps": 1, "speed": 1.0})
    s.run(8.0)
    assert s.log[-1].phase == "circle"
    errors = [
        float(np.linalg.norm(s.truth_at(r.time_s) - r.reference_ned_m))
        for r in s.log[-64:]
        if r.reference_ned_m is not None
    ]
    assert max(errors) < 0.05


def test_bad_command_arguments_are_refused_by_name() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    with pytest.raises(ValueError, match="position_ned_m"):
        s.command("goto", {"position_ned_m": [1, 2]})
    with pytest.raises(ValueError, match="figure8 or circle"):
        s.command("trajectory", {"name": "spiral"})
    with pytest.raises(ValueError, match="unknown command"):
        s.command("barrel_roll")


@pytest.mark.slow
def test_unsafe_gotos_are_refused_and_every_command_is_answered_truly() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("hold")
    s.run(0.1)
    assert s.replies() == [{"refused": "hold", "reason": "hold refused: not possible in state connected"}]
    s.command("takeoff")
    s.run(10.0)
    assert s.replies() == [{"accepted": "takeoff", "detail": "start"}]
    for target, rule in (([8.0, 0.0, -0.4], "geofence"), ([0.0, 0.0, 0.4], "above the ground")):
        with pytest.raises(ValueError, match=rule):
            s.command("goto", {"position_ned_m": target})
    with pytest.raises(ValueError, match="finite numbers"):
        s.command("goto", {"position_ned_m": [True, False, -1.0]})
    s.command("goto", {"position_ned_m": [0.5, 0.0, -0.6]})
    s.run(0.2)
    assert s.replies() == [{"accepted": "goto", "detail": "track"}]
    assert s.log[-1].phase == "goto"


@pytest.mark.slow
def test_estop_wins_over_a_command_in_the_same_tick_and_only_the_kill_goes_out() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("takeoff")
    s.run(8.0)
    assert s.gateway.supervisor.state is State.TRACKING
    s.replies()
    s.command("land")
    s.command("estop")  # taken at once: the queued land is refused in the same tick
    replies = s.replies()
    assert replies == [
        {"refused": "land", "reason": "refused: estop in the same tick"},
        {"accepted": "estop", "detail": "emergency stop"},
    ]
    out = s.gateway.datagrams_to_send(s.t)
    codec = mav.MAVLink(None)
    kinds = [codec.parse_char(d).get_type() for d in out]
    assert kinds == ["COMMAND_LONG"], kinds
    sent = s.gateway.session.counters["setpoints_sent"]
    s.run(1.0)
    stopped: State = s.gateway.supervisor.state
    assert stopped is State.STOPPED
    assert s.gateway.session.counters["setpoints_sent"] == sent  # nothing after the kill
    assert not s.sim.truth(0).armed


@pytest.mark.slow
def test_after_landing_the_vehicle_flies_again_on_start_without_a_restart() -> None:
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("takeoff")
    s.run(8.0)
    s.command("land")
    landed = False
    for _ in range(30):
        s.run(0.5)
        if s.gateway.supervisor.state is State.LANDED and not s.sim.truth(0).armed:
            landed = True
            break
    assert landed, s.gateway.supervisor.reason
    s.run(1.0)
    s.replies()
    s.command("start")
    s.run(8.0)
    assert s.replies()[0]["accepted"] == "start"
    second: State = s.gateway.supervisor.state
    assert second is State.TRACKING, s.gateway.supervisor.reason
    assert -s.sim.truth(0).position_ned_m[2] > 0.3  # airborne again


@pytest.mark.slow
def test_a_delayed_lossy_link_is_measured_and_flown_through() -> None:
    """40% loss both ways + 50 ms, latency not configured: TIMESYNC measures it, the look-ahead
    integrates the setpoints in flight, every setpoint goes twice, and the figure-8 holds 2 cm."""
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    lossy = LinkProfile(loss=0.4, latency_s=0.05)
    sim = Simulation([spec], SimSettings(uplink=lossy, downlink=lossy, seed=1), 0.0)
    s = stack(GatewaySettings(shipped_vehicle("iris"), default_tuning(), mission_laps=1), sim)
    s.run(2.0)
    s.command("start")
    starts = 1
    while s.t < 120.0 and s.gateway.supervisor.state not in (State.LANDED, State.STOPPED):
        s.run(1.0)
        if s.gateway.supervisor.state is State.CONNECTED and starts < 3:
            # Arming confirms on 1 Hz heartbeats: at 40% loss both ways it misses the 5 s arming
            # timeout about one time in ten (10 seeds measured); an operator starts again.
            s.command("start")
            starts += 1
    assert s.gateway.supervisor.state is State.LANDED, s.gateway.supervisor.transitions
    assert s.gateway.link_latency_s == pytest.approx(0.05, abs=0.005)
    counters = s.gateway.counters
    assert counters["setpoints_repeated"] >= 0.9 * counters["ticks"] - 200  # all but the ground ticks
    rms = float(np.sqrt(np.mean(s.errors_by_phase()["figure8"] ** 2)))
    assert rms <= 0.02, f"figure-8 RMS {rms * 1000:.1f} mm"


def test_a_link_that_loses_nothing_gets_no_repeats_and_one_that_starts_losing_does() -> None:
    """Repeats hedge a lossy link; on one that loses nothing they only double the uplink and the
    vehicle's work. The downlink starting to lose (the vehicle's sequence shows the gaps) turns
    them on within the next ticks."""
    s = _stack(loss=0.0, latency_s=0.0)
    s.run(2.0)
    s.command("start")
    while s.t < 20.0 and s.gateway.supervisor.state is not State.TRACKING:
        s.run(0.5)
    s.run(3.0)
    counters, link = s.gateway.counters, s.gateway.session.counters
    assert s.gateway.supervisor.state is State.TRACKING and link["setpoints_sent"] > 100
    assert counters["setpoints_repeated"] == 0 and not s.gateway.session.lossy(s.t)
    vehicle = s.sim.vehicles[0]
    vehicle.downlink.set_profile(LinkProfile(loss=0.2), s.t)
    s.run(1.0)
    assert link["downlink_frames_missed"] > 0 and counters["setpoints_repeated"] >= 10


def test_a_radio_budget_turns_the_repeats_off() -> None:
    s = _stack(loss=0.0, latency_s=0.02)
    s.gateway.settings = dataclasses.replace(s.gateway.settings, uplink_rate_hz=16.0)
    s.run(2.0)
    s.command("arm")
    s.run(3.0)
    assert s.gateway.supervisor.state is State.ARMED and s.gateway.counters["setpoints_repeated"] == 0


def test_an_abandoned_arming_is_taken_back_with_a_disarm() -> None:
    """The vehicle arms, but nothing it says reaches the gateway: the gateway gives up ARMING (the
    vehicle fell silent), and the ARM it sent is taken back, so no vehicle stays armed by an
    attempt given up."""
    s = _stack(
        loss=0.0, latency_s=0.02, trim_telemetry=False
    )  # the commands counted below: streams asked, OFFBOARD, ARM
    s.run(2.0)
    vehicle = s.sim.vehicles[0]
    s.command("start")
    asked = len(PX4.requested_streams_hz)
    while s.t < 10.0 and s.gateway.session.counters["commands_sent"] < asked + 2:  # then OFFBOARD, then the ARM
        s.run(0.01)
    vehicle.downlink.set_profile(LinkProfile(loss=1.0), s.t)
    s.run(VEHICLE_TIMEOUT_S - 0.5)
    assert vehicle.endpoint.armed  # armed, though the gateway cannot know it
    s.run(5.0)
    assert s.gateway.supervisor.transitions[-1][1:3] == (State.ARMING, State.DISCONNECTED)
    assert s.gateway.counters["disarm_after_failed_arming"] == 1
    s.run(1.0)
    assert not vehicle.endpoint.armed
