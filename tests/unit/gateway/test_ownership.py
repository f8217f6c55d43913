"""The ownership rule (gateway/ownership.py): one owner per vehicle, ordered claims, no take-back."""

from __future__ import annotations

import pytest

from gateway.ownership import (
    Claim,
    Lost,
    Ownership,
    OwnershipSettings,
    Role,
    Standby,
    Standing,
    Took,
    parse_token_key,
    valid_gateway_id,
)

SETTINGS = OwnershipSettings(settle_s=0.05, grace_s=0.1)
WALL = 1_000_000


def standing(o: Ownership) -> Standing:
    """Read afresh (a method call may change it; mypy would keep the last narrowed value)."""
    return o.standing


def started(gateway_id: str, role: Role, others: tuple[Claim, ...] = ()) -> Ownership:
    """A gateway that joined at t = 0, heard ``others`` at once, and stepped past its settle time."""
    o = Ownership("vehicle1", gateway_id, role, SETTINGS, 0.0)
    for claim in others:
        o.token_put(claim, 0.01)
    o.step(0.06, WALL, True)
    o.step(0.12, WALL + 60, True)
    return o


def test_a_primary_claims_a_free_vehicle_and_flies_only_once_its_claim_settled() -> None:
    o = Ownership("vehicle1", "gw-a", Role.PRIMARY, SETTINGS, 0.0)
    o.step(0.01, WALL, True)
    assert o.standing is Standing.STARTING and o.mine is None
    o.step(0.06, WALL + 60, True)
    assert standing(o) is Standing.CLAIMING and not o.flies
    assert o.mine == Claim("gw-a", WALL + 60)
    o.step(0.12, WALL + 120, True)
    assert o.flies and o.take_events() == [Took("claimed")]


def test_the_start_listens_for_its_whole_window_from_when_the_loop_runs() -> None:
    """Declared at 0, the loop running only from 0.2 (a long start): the owner's token, queued
    meanwhile and heard at 0.21, still keeps a primary from claiming the vehicle."""
    o = Ownership("vehicle1", "gw-a", Role.PRIMARY, SETTINGS, 0.0)
    o.listen_from(0.2)
    o.step(0.2, WALL, True)
    assert standing(o) is Standing.STARTING
    o.token_put(Claim("gw-b", 5), 0.21)
    o.step(0.26, WALL + 60, True)
    assert standing(o) is Standing.STANDBY and o.mine is None
    late = Ownership("vehicle1", "gw-a", Role.PRIMARY, SETTINGS, 0.0)
    late.step(0.2, WALL, True)  # without it: the window ran out before the token could be heard
    assert standing(late) is Standing.CLAIMING
    late.listen_from(0.3)  # after the start: no effect
    assert late.since_s == 0.2


def test_a_primary_finding_the_vehicle_owned_stands_by_and_does_not_take_it_back() -> None:
    o = started("gw-a", Role.PRIMARY, (Claim("gw-b", 5),))
    assert o.standing is Standing.STANDBY and o.mine is None and o.owner_id == "gw-b"
    assert o.claim(1.0, WALL) == "gw-b owns vehicle1: release it there first"


def test_a_standby_never_claims_at_start() -> None:
    o = started("gw-b", Role.STANDBY)
    o.step(5.0, WALL + 5000, True)
    assert o.standing is Standing.STANDBY and o.mine is None


def test_a_standby_takes_over_when_the_owner_goes_and_stays_gone_for_the_grace() -> None:
    owner = Claim("gw-a", WALL)
    o = started("gw-b", Role.STANDBY, (owner,))
    o.token_gone(owner, 1.0)
    o.step(1.05, WALL + 1000, True)
    assert o.standing is Standing.STANDBY, "within the grace: the owner may be moving to its next router"
    assert o.next_deadline(1.05) == pytest.approx(1.1)
    o.step(1.1, WALL + 1100, True)
    assert standing(o) is Standing.CLAIMING and o.mine is not None and o.mine.claim > owner.claim
    o.step(1.16, WALL + 1160, True)
    assert o.flies and o.take_events() == [Took("took over", from_owner=True)]


def test_an_owner_moving_to_its_next_router_is_no_death() -> None:
    owner = Claim("gw-a", WALL)
    o = started("gw-b", Role.STANDBY, (owner,))
    o.token_gone(owner, 1.0)
    o.token_put(owner, 1.003)  # re-declared by the client on its next router
    o.step(2.0, WALL + 2000, True)
    assert o.standing is Standing.STANDBY and o.mine is None


def test_two_standbys_claiming_one_death_settle_on_one_owner_before_either_flies() -> None:
    owner = Claim("gw-a", WALL)
    b, c = started("gw-b", Role.STANDBY, (owner,)), started("gw-c", Role.STANDBY, (owner,))
    for o in (b, c):
        o.token_gone(owner, 1.0)
        o.step(1.1, WALL + 1100, True)
    assert b.mine is not None and c.mine is not None and b.mine.claim == c.mine.claim
    b.token_put(c.mine, 1.12)
    c.token_put(b.mine, 1.12)
    b.step(1.16, WALL + 1160, True)
    c.step(1.16, WALL + 1160, True)
    assert (b.flies, c.flies) == (True, False), "equal claims: the smaller gateway id wins"
    assert c.standing is Standing.STANDBY and c.take_events() == []


def test_an_owner_cut_off_from_every_router_yields_at_once_and_comes_back_a_standby() -> None:
    o = started("gw-a", Role.PRIMARY)
    o.token_put(Standby("gw-b"), 0.5)
    assert o.flies and o.standbys == {"gw-b"}
    o.take_events()
    o.step(1.0, WALL + 1000, False)
    o.step(1.05, WALL + 1050, True)
    assert o.flies, "a client moving to its next router hears none for a moment: not cut off"
    o.step(1.1, WALL + 1100, False)
    o.step(1.15, WALL + 1150, False)
    assert o.flies
    o.step(1.21, WALL + 1210, False)
    assert not o.flies and o.standing is Standing.CUT_OFF and o.mine is None
    assert o.take_events() == [Lost("cut off from every Zenoh router")]
    o.step(1.25, WALL + 1250, True)
    assert o.standing is Standing.STANDBY
    o.step(10.0, WALL + 10_000, True)
    assert o.mine is None, "back on Zenoh, it does not claim by itself"


def test_a_returning_old_owner_yields_to_the_later_claim() -> None:
    """The old owner's session comes back (its token re-declared by Zenoh) beside the standby's newer
    claim: the old one is outranked and yields; the new owner ignores the older token."""
    old = started("gw-a", Role.PRIMARY)
    new = Ownership("vehicle1", "gw-b", Role.STANDBY, SETTINGS, 0.0)
    assert old.mine is not None
    new.token_put(old.mine, 0.01)
    new.step(0.06, WALL, True)
    new.token_gone(old.mine, 1.0)  # its lease ran out at the routers
    new.step(1.1, WALL + 1100, True)
    new.step(1.2, WALL + 1200, True)
    assert new.flies and new.mine is not None
    new.token_put(old.mine, 2.0)
    assert new.flies, "an older claim does not move the owner"
    old.take_events()
    old.token_put(new.mine, 2.0)
    assert not old.flies and old.take_events() == [Lost(f"outranked by gw-b's claim {new.mine.claim}")]


def test_a_claim_is_later_than_every_claim_seen_even_on_a_slow_wall_clock() -> None:
    o = started("gw-b", Role.STANDBY, (Claim("gw-a", WALL + 10_000),))
    o.token_gone(Claim("gw-a", WALL + 10_000), 1.0)
    o.step(1.2, WALL, True)
    assert o.mine == Claim("gw-b", WALL + 10_001)


def test_release_hands_the_vehicle_to_a_standby_and_claim_takes_it_back_when_free() -> None:
    a = started("gw-a", Role.PRIMARY)
    a.take_events()
    assert a.release(1.0) is None
    assert not a.flies and a.take_events() == [Lost("released")]
    assert a.release(1.1) == "not the owner of vehicle1 (standing: standby)"
    a.step(5.0, WALL + 5000, True)
    assert a.mine is None, "a released vehicle is not reclaimed by itself"
    assert a.claim(5.0, WALL + 5000) is None and a.standing is Standing.CLAIMING
    assert a.claim(5.01, WALL + 5010) == "already claiming"


def test_token_keys_parse_and_strays_are_not_claims() -> None:
    assert parse_token_key("vehicle1", "gateway/vehicle1/alive/gw-a/17") == Claim("gw-a", 17)
    assert parse_token_key("vehicle1", "gateway/vehicle1/alive/gw-b/standby") == Standby("gw-b")
    assert Claim("gw-a", 17).key("vehicle1") == "gateway/vehicle1/alive/gw-a/17"
    for stray in (
        "gateway/vehicle1/alive",
        "gateway/vehicle1/alive/gw-a",
        "gateway/vehicle1/alive/gw-a/x",
        "gateway/vehicle2/alive/gw-a/1",
        "gateway/vehicle1/alive/gw-a/1/2",
    ):
        assert parse_token_key("vehicle1", stray) is None, stray


def test_gateway_ids_are_one_key_chunk() -> None:
    assert valid_gateway_id("lab-host_2.a")
    for bad in ("", "a/b", "a*", "$x", "é", "x" * 65):
        assert not valid_gateway_id(bad)
    with pytest.raises(ValueError, match="one key chunk"):
        Ownership("vehicle1", "a/b", Role.PRIMARY, SETTINGS, 0.0)


def test_a_lone_owner_cut_off_flies_on_and_says_so() -> None:
    """Nobody could take over (no standby token seen, or it went): a router restart must not
    orphan the vehicle. A standby that appears meanwhile never claims: it did not see the owner go."""
    o = started("gw-a", Role.PRIMARY)
    o.token_put(Standby("gw-b"), 0.5)
    o.token_gone(Standby("gw-b"), 0.6)  # it went for good
    o.take_events()
    o.step(10.0, WALL + 10_000, False)
    o.step(10.2, WALL + 10_200, False)
    assert o.flies and o.status()["cut_off"] is True and o.take_events() == []
    o.step(11.0, WALL + 11_000, True)
    assert o.flies and o.status()["cut_off"] is False
    o.stalled(12.0, 2.5)
    assert o.flies, "a stall with nobody to take over yields nothing"


def test_a_standby_whose_token_the_partition_took_a_moment_earlier_still_counts() -> None:
    """Zenoh drops the far side's tokens from this gateway's view as the routers' session ends,
    just before the gateway knows it is cut off: the standby is still there."""
    o = started("gw-a", Role.PRIMARY)
    o.token_put(Standby("gw-b"), 0.5)
    o.take_events()
    o.token_gone(Standby("gw-b"), 3.0)
    o.step(3.05, WALL + 3050, False)
    o.step(3.2, WALL + 3200, False)
    assert not o.flies and o.take_events() == [Lost("cut off from every Zenoh router")]


def test_a_standby_shows_itself_by_a_token_while_it_stands_by() -> None:
    o = started("gw-b", Role.STANDBY, (Claim("gw-a", WALL),))
    assert o.standby_token == Standby("gw-b")
    assert Standby("gw-b").key("vehicle1") == "gateway/vehicle1/alive/gw-b/standby"
    o.token_gone(Claim("gw-a", WALL), 1.0)
    o.step(1.2, WALL + 1200, True)
    assert o.standing is Standing.CLAIMING and o.standby_token is None


def test_an_owner_whose_process_stalled_past_its_lease_yields_and_a_standby_does_nothing() -> None:
    owner, standby = started("gw-a", Role.PRIMARY), started("gw-b", Role.STANDBY, (Claim("gw-a", WALL),))
    owner.token_put(Standby("gw-b"), 0.5)
    owner.take_events()
    owner.stalled(3.0, 2.5)
    standby.stalled(3.0, 2.5)
    assert not owner.flies and owner.take_events() == [Lost("the gateway stalled 2.50 s, past its Zenoh lease")]
    assert standby.standing is Standing.STANDBY and standby.take_events() == []
