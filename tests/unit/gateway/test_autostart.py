"""mission.autostart on a manual clock: retried when refused or fallen back, never after take-off."""

from __future__ import annotations

from gateway.autostart import Autostart
from gateway.supervisor import State


def test_a_refused_start_is_retried_after_a_second() -> None:
    auto = Autostart()
    assert auto.due(State.CONNECTED, 0.0)
    auto.issued(7)
    assert not auto.due(State.CONNECTED, 0.1)  # waiting for the reply
    assert auto.replied(7, {"refused": "start", "reason": "no fresh mocap"}, 0.2) == "no fresh mocap"
    assert not auto.due(State.CONNECTED, 0.5)
    assert auto.due(State.CONNECTED, 1.3)


def test_an_arming_that_falls_back_is_retried_up_to_the_limit() -> None:
    auto = Autostart(attempts=2)
    for attempt in range(2):
        now = 10.0 * attempt
        assert auto.due(State.CONNECTED, now)
        auto.issued(attempt)
        assert auto.replied(attempt, {"accepted": "start", "detail": "start"}, now) is None
        assert auto.observe(State.ARMING, now + 1) is None
        assert auto.observe(State.CONNECTED, now + 5) == "the attempt fell back to CONNECTED"
    assert not auto.due(State.CONNECTED, 100.0) and auto.done


def test_the_waits_double_so_the_attempts_outlast_px4s_preflight_disarm() -> None:
    """Five attempts, 1, 2, 4 and 8 s apart: more than COM_DISARM_PRFLT (10 s) from first to last,
    so a vehicle left armed on the ground by a late ARM is disarmed before the attempts run out."""
    auto = Autostart()
    now, starts = 0.0, []
    while auto.due(State.CONNECTED, now) or not auto.done:
        if auto.due(State.CONNECTED, now):
            starts.append(now)
            auto.issued(len(starts))
            reason = "start refused: the vehicle is armed on the ground under another controller"
            assert auto.replied(len(starts), {"refused": "start", "reason": reason}, now) == reason
            assert auto.delay_s == 2.0 ** (len(starts) - 1)
        now = round(now + 0.5, 6)
        assert now < 60.0
    assert starts == [0.0, 1.0, 3.0, 7.0, 15.0]
    assert starts[-1] - starts[0] > 10.0


def test_once_airborne_it_never_starts_again() -> None:
    auto = Autostart()
    auto.due(State.CONNECTED, 0.0)
    auto.issued(1)
    auto.replied(1, {"accepted": "start", "detail": "start"}, 0.0)
    auto.observe(State.TAKEOFF, 3.0)
    assert auto.observe(State.LANDED, 60.0) is None
    assert not auto.due(State.CONNECTED, 61.0)


def test_other_commands_replies_are_not_its_business() -> None:
    auto = Autostart()
    auto.due(State.CONNECTED, 0.0)
    auto.issued(1)
    assert auto.replied(2, {"refused": "hold", "reason": "no"}, 0.0) is None
    assert not auto.due(State.CONNECTED, 5.0)
