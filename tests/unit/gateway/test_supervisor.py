"""Every supervisor transition, on a manual clock."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.phases import Phase
from gateway.supervisor import Command, Observation, Output, State, Supervisor, SupervisorSettings, Verdict

GOOD = Observation(
    now=0.0,
    vehicle_connected=True,
    vehicle_offboard=False,
    vehicle_armed=False,
    vehicle_on_ground=True,
    mode_confirmed=False,
    arm_refused=False,
    mocap_age_s=0.005,
    estimate_ok=True,
    inside_geofence=True,
    mission_phase=None,
)


def _obs(now: float, **changes: object) -> Observation:
    return dataclasses.replace(GOOD, now=now, **changes)  # type: ignore[arg-type]


def _flying(phase: Phase = Phase.TAKEOFF) -> Supervisor:
    sup = Supervisor()
    sup.step(_obs(0.0))
    sup.command("start")
    sup.step(_obs(0.1))
    sup.step(_obs(1.0, mode_confirmed=True, vehicle_offboard=True))
    sup.step(
        _obs(
            1.2,
            mode_confirmed=True,
            vehicle_offboard=True,
            vehicle_armed=True,
            vehicle_on_ground=True,
            mission_phase=phase,
        )
    )
    assert sup.state is State.TAKEOFF
    return sup


def _airborne(now: float, **changes: object) -> Observation:
    base = dict(
        vehicle_offboard=True,
        vehicle_armed=True,
        vehicle_on_ground=False,
        mode_confirmed=True,
        mission_phase=Phase.FIGURE8,
    )
    base.update(changes)
    return _obs(now, **base)


def test_connects_only_with_vehicle_mocap_and_estimate() -> None:
    sup = Supervisor()
    assert sup.step(_obs(0.0, vehicle_connected=False)).state is State.DISCONNECTED
    assert sup.step(_obs(0.1, mocap_age_s=1.0)).state is State.DISCONNECTED
    assert sup.step(_obs(0.2, estimate_ok=False)).state is State.DISCONNECTED
    decision = sup.step(_obs(0.3))
    assert decision.state is State.CONNECTED and decision.output is Output.NOTHING  # no control without a command
    assert sup.step(_obs(0.4, vehicle_connected=False)).state is State.DISCONNECTED


def test_arming_streams_first_then_requests_offboard_then_arms() -> None:
    sup = Supervisor(SupervisorSettings(stream_before_offboard_s=0.5))
    sup.step(_obs(0.0))
    sup.command("start")
    first = sup.step(_obs(0.1))
    assert first.state is State.ARMING and first.output is Output.IDLE and not first.request_offboard
    ask = sup.step(_obs(0.7))
    assert ask.request_offboard and not ask.request_arm
    assert not sup.step(_obs(0.8)).request_offboard  # asked once
    arm = sup.step(_obs(1.0, mode_confirmed=True, vehicle_offboard=True))
    assert arm.request_arm
    armed = sup.step(
        _obs(1.2, mode_confirmed=True, vehicle_offboard=True, vehicle_armed=True, mission_phase=Phase.TAKEOFF)
    )
    assert armed.state is State.TAKEOFF and armed.output is Output.CONTROL


@pytest.mark.parametrize(("changes", "reason"), [({"arm_refused": True}, "refused"), ({}, "timed out")])
def test_arming_failures_return_to_connected(changes: dict[str, object], reason: str) -> None:
    sup = Supervisor()
    sup.step(_obs(0.0))
    sup.command("start")
    sup.step(_obs(0.1))
    now = 0.2 if changes else 6.0
    assert sup.step(_obs(now, **changes)).state is State.CONNECTED
    assert reason in sup.reason


def test_start_without_fresh_mocap_is_refused() -> None:
    sup = Supervisor()
    sup.step(_obs(0.0))
    sup.command("start")
    assert sup.step(_obs(0.1, mocap_age_s=0.5)).state is State.CONNECTED
    assert "refused" in sup.reason


def test_takeoff_tracking_hold_resume_land_landed_and_the_paused_mission_clock() -> None:
    sup = _flying()
    assert sup.step(_airborne(2.0)).state is State.TRACKING
    sup.command("hold")
    assert sup.step(_airborne(3.0)).state is State.HOLD
    assert sup.mission_time(5.0) == pytest.approx(3.0)  # held since 3 s
    sup.command("resume")
    assert sup.step(_airborne(5.0)).state is State.TRACKING
    assert sup.mission_time(6.0) == pytest.approx(4.0)
    assert sup.step(_airborne(7.0, mission_phase=Phase.LAND)).state is State.LANDING
    assert sup.step(_airborne(8.0, mission_phase=Phase.TOUCHDOWN)).state is State.LANDING
    landed = sup.step(_airborne(9.0, mission_phase=Phase.TOUCHDOWN, vehicle_on_ground=True))
    assert landed.state is State.LANDED and landed.output is Output.NOTHING


def test_a_land_command_and_a_disarm_while_landing() -> None:
    sup = _flying()
    sup.step(_airborne(2.0))
    sup.command("land")
    assert sup.step(_airborne(2.5)).state is State.LANDING
    assert sup.step(_airborne(4.0, vehicle_armed=False)).state is State.LANDED  # PX4's auto-disarm after touchdown


@pytest.mark.parametrize("changes", [{"inside_geofence": False}, {"estimate_ok": False}])
def test_geofence_and_divergence_land(changes: dict[str, object]) -> None:
    sup = _flying()
    sup.step(_airborne(2.0))
    assert sup.step(_airborne(2.1, **changes)).state is State.LANDING


def test_short_mocap_gaps_are_flown_through_and_long_ones_descend_level() -> None:
    sup = _flying()
    sup.step(_airborne(2.0))
    assert sup.step(_airborne(2.2, mocap_age_s=0.2)).state is State.TRACKING  # predicted on the model
    descend = sup.step(_airborne(2.8, mocap_age_s=0.8))
    assert descend.state is State.DESCENDING and descend.output is Output.DESCEND
    assert sup.step(_airborne(3.5, mocap_age_s=1.5, vehicle_on_ground=True)).state is State.LANDED


@pytest.mark.parametrize(
    ("changes", "why"),
    [({"vehicle_connected": False}, "fell silent"), ({"vehicle_offboard": False}, "left OFFBOARD")],
)
def test_a_descent_streams_nothing_to_a_vehicle_that_is_gone(changes: dict[str, object], why: str) -> None:
    sup = _flying()
    sup.step(_airborne(2.0))
    assert sup.step(_airborne(2.8, mocap_age_s=0.8)).state is State.DESCENDING
    gone = sup.step(_airborne(3.0, mocap_age_s=1.0, **changes))
    assert gone.state is State.STOPPED and gone.output is Output.NOTHING and why in gone.reason


@pytest.mark.parametrize("descending", [False, True])
def test_a_vehicle_restart_stops_the_stream_and_start_flies_it_again(descending: bool) -> None:
    sup = _flying()
    sup.step(_airborne(2.0, mocap_age_s=0.8 if descending else 0.005))
    restarted = sup.step(_obs(2.5, vehicle_restarted=True))  # the new autopilot: disarmed on the ground
    assert restarted.state is State.STOPPED and restarted.output is Output.NOTHING
    assert "restarted" in restarted.reason
    assert sup.step(_obs(2.6)).state is State.STOPPED  # nothing happens without a command
    sup.command("start")
    assert sup.step(_obs(2.7)).state is State.ARMING


def test_a_restart_seen_after_its_heartbeat_landed_a_descent_still_stops() -> None:
    """The new autopilot's HEARTBEAT (disarmed) can come before its first boot-clock message: the
    descent ends LANDED on the disarm, then the restart says what really happened."""
    sup = _flying()
    sup.step(_airborne(2.0, mocap_age_s=0.8))
    assert sup.step(_airborne(2.6, mocap_age_s=1.4)).state is State.DESCENDING
    assert sup.step(_airborne(2.7, mocap_age_s=1.5, vehicle_armed=False)).state is State.LANDED
    restarted = sup.step(_obs(2.75, vehicle_restarted=True))
    assert restarted.state is State.STOPPED and "restarted" in restarted.reason
    sup.command("start")
    assert sup.step(_obs(2.8)).state is State.ARMING


def test_a_restart_seen_on_the_ground_changes_nothing() -> None:
    sup = Supervisor()
    sup.step(_obs(0.0))
    assert sup.step(_obs(0.1, vehicle_restarted=True)).state is State.CONNECTED


def test_a_vehicle_that_leaves_offboard_is_not_fought() -> None:
    sup = _flying()
    sup.step(_airborne(2.0))
    decision = sup.step(_airborne(2.1, vehicle_offboard=False))
    assert decision.state is State.STOPPED and decision.output is Output.NOTHING


def test_estop_kills_and_a_fault_stops_the_stream() -> None:
    sup = _flying()
    sup.command("estop")
    decision = sup.step(_airborne(2.0))
    assert decision.state is State.STOPPED and decision.request_kill
    other = _flying()
    other.fault(2.0, "NaN in the setpoint")
    assert other.step(_airborne(2.1)).output is Output.NOTHING
    assert "internal fault" in other.reason
    with pytest.raises(ValueError, match="unknown command"):
        other.command("barrel_roll")


def test_start_on_a_flying_vehicle_engages_from_a_hold_and_never_arms() -> None:
    sup = Supervisor()
    flying = {"vehicle_armed": True, "vehicle_on_ground": False}
    sup.step(_obs(0.0, **flying))
    assert sup.state is State.CONNECTED
    assert sup.step(_obs(0.1, **flying)).output is Output.NOTHING  # nothing without a command
    sup.command("start")
    first = sup.step(_obs(0.2, **flying))
    assert first.state is State.ENGAGING and first.output is Output.CONTROL and not first.request_arm
    assert sup.step(_obs(0.8, **flying)).request_offboard
    held = sup.step(_obs(1.5, vehicle_offboard=True, mode_confirmed=True, **flying))
    assert held.state is State.HOLD and not held.request_arm


def test_engaging_gives_up_if_offboard_is_not_confirmed() -> None:
    sup = Supervisor()
    flying = {"vehicle_armed": True, "vehicle_on_ground": False}
    sup.step(_obs(0.0, **flying))
    sup.command("start")
    sup.step(_obs(0.1, **flying))
    assert sup.step(_obs(6.0, **flying)).state is State.STOPPED


def test_start_is_refused_for_a_vehicle_armed_on_the_ground_by_someone_else() -> None:
    sup = Supervisor()
    sup.step(_obs(0.0, vehicle_armed=True))
    sup.command("start")
    assert sup.step(_obs(0.1, vehicle_armed=True)).state is State.CONNECTED
    assert "another controller" in sup.reason


def test_arm_then_takeoff_on_a_second_command() -> None:
    sup = Supervisor()
    sup.step(_obs(0.0))
    sup.command("arm")
    sup.step(_obs(0.1))
    sup.step(_obs(1.0, mode_confirmed=True, vehicle_offboard=True))
    armed = sup.step(_obs(1.2, mode_confirmed=True, vehicle_offboard=True, vehicle_armed=True))
    assert armed.state is State.ARMED and armed.output is Output.IDLE
    sup.command("start")
    flying = sup.step(
        _obs(2.0, mode_confirmed=True, vehicle_offboard=True, vehicle_armed=True, mission_phase=Phase.TAKEOFF)
    )
    assert flying.state is State.TAKEOFF
    idle = Supervisor()
    idle.step(_obs(0.0))
    idle.command("arm")
    idle.step(_obs(0.1))
    idle.step(_obs(1.0, mode_confirmed=True, vehicle_offboard=True))
    idle.step(_obs(1.2, mode_confirmed=True, vehicle_offboard=True, vehicle_armed=True))
    assert idle.step(_obs(12.0, vehicle_offboard=True)).state is State.CONNECTED  # PX4's preflight auto-disarm


def test_estop_wins_over_a_start_queued_in_the_same_tick() -> None:
    sup = _flying()
    sup.command("estop")
    sup.command("start")
    decision = sup.step(_airborne(2.0))
    assert decision.state is State.STOPPED and decision.output is Output.NOTHING and decision.request_kill
    assert [(v.command, v.accepted) for v in decision.verdicts] == [("estop", True), ("start", False)]
    assert "estop in the same tick" in decision.verdicts[1].reason
    after = sup.step(_airborne(2.1))
    assert after.state is State.STOPPED and after.output is Output.NOTHING and not after.verdicts


def test_every_command_gets_a_true_verdict() -> None:
    sup = Supervisor()
    sup.command("hold")
    (verdict,) = sup.step(_obs(0.0)).verdicts
    assert not verdict.accepted and verdict.reason == "hold refused: not possible in state connected"
    sup.command("start")
    (verdict,) = sup.step(_obs(0.1, mocap_age_s=1.0)).verdicts
    assert not verdict.accepted and "no fresh mocap" in verdict.reason
    sup.command("start")
    (verdict,) = sup.step(_obs(0.2)).verdicts
    assert verdict.accepted and sup.state is State.ARMING
    flying = _flying(Phase.FIGURE8)
    flying.step(_airborne(2.0))
    flying.command("hold")
    (verdict,) = flying.step(_airborne(2.1)).verdicts
    assert verdict == Verdict(Command.HOLD, True, "hold")
    flying.command("hold")
    (verdict,) = flying.step(_airborne(2.2)).verdicts
    assert not verdict.accepted and "state hold" in verdict.reason


def test_after_landing_start_flies_again_and_engaging_may_land() -> None:
    sup = _flying(Phase.FIGURE8)
    sup.command("land")
    sup.step(_airborne(2.0))
    sup.step(_airborne(3.0, vehicle_armed=False))
    assert sup.state is State.LANDED
    sup.command("start")
    decision = sup.step(_obs(4.0))
    assert decision.verdicts[0].accepted and decision.state is State.ARMING
    engaging = Supervisor()
    engaging.step(_obs(0.0))
    engaging.command("start")
    engaging.step(_airborne(0.1, vehicle_offboard=False, mode_confirmed=False))
    assert engaging.state is State.ENGAGING
    engaging.command("land")
    assert engaging.step(_airborne(0.2, vehicle_offboard=False)).state is State.LANDING


def test_standing_down_stops_only_arming_and_armed() -> None:
    sup = Supervisor()
    sup.step(_obs(0.0))
    assert not sup.stand_down(0.1, "shutdown") and sup.state is State.CONNECTED
    sup.command("arm")
    assert sup.step(_obs(0.2)).state is State.ARMING
    assert sup.stand_down(0.3, "shutdown")
    assert sup.step(_obs(0.4)).state is State.STOPPED
