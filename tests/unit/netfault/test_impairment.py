"""The proxy's impairment model on a manual clock: each fate at its rate, seeded, bad tables refused."""

from __future__ import annotations

import itertools

import pytest

from netfault.impairment import Direction, Impairment


def _run(impairment: Impairment, n: int = 20_000, seed: int = 3) -> tuple[Direction, list[bytes]]:
    direction = Direction(impairment, seed)
    arrived: list[bytes] = []
    for i in range(n):
        direction.offer(i.to_bytes(4, "little"), i * 0.01)
        arrived += direction.due(i * 0.01)
    arrived += direction.due(1e9)
    return direction, arrived


def test_the_default_passes_everything_in_order() -> None:
    direction, arrived = _run(Impairment(), n=1000)
    assert arrived == [i.to_bytes(4, "little") for i in range(1000)]
    assert direction.counts == {"offered": 1000, "delivered": 1000}


def test_iid_loss_drops_its_share() -> None:
    direction, arrived = _run(Impairment(loss=0.4))
    assert direction.counts["lost"] + len(arrived) == 20_000
    assert 0.38 < direction.counts["lost"] / 20_000 < 0.42


def test_bursts_lose_in_runs_at_the_chain_s_rate() -> None:
    burst = Impairment(burst_enter=0.02, burst_leave=0.25, burst_loss=1.0)
    _, arrived = _run(burst, n=50_000)
    got = {int.from_bytes(d, "little") for d in arrived}
    runs, current = [], 0
    for i in range(50_000):
        if i in got:
            if current:
                runs.append(current)
            current = 0
        else:
            current += 1
    expected_share = 0.02 / (0.02 + 0.25)  # the chain's stationary bad share
    assert abs(1 - len(got) / 50_000 - expected_share) < 0.015
    assert 3.0 < sum(runs) / len(runs) < 5.0  # mean burst 1 / burst_leave = 4 datagrams


def test_delay_jitter_reorder_and_duplicates() -> None:
    direction = Direction(Impairment(delay_s=0.05, jitter_s=0.01, reorder=0.2, duplicate=0.1), 1)
    direction.offer(b"a", 0.0)
    assert direction.due(0.049) == []
    assert direction.next_due() is not None and 0.05 <= direction.next_due() <= 0.09  # type: ignore[operator]
    _, arrived = _run(Impairment(delay_s=0.05, jitter_s=0.01, reorder=0.2, duplicate=0.1))
    order = [int.from_bytes(d, "little") for d in arrived]
    assert 0.08 < (len(order) - 20_000) / 20_000 < 0.12  # duplicates
    assert sum(1 for a, b in itertools.pairwise(order) if b < a) > 1000  # overtaken


def test_a_blackout_drops_everything_until_it_ends() -> None:
    direction = Direction(Impairment(), 0)
    direction.blackout_until = 1.0
    direction.offer(b"x", 0.5)
    direction.offer(b"y", 1.0)
    assert direction.due(2.0) == [b"y"] and direction.counts["blackout"] == 1


def test_the_same_seed_gives_the_same_fates() -> None:
    a = _run(Impairment(loss=0.3, jitter_s=0.02, reorder=0.1), n=2000, seed=9)[1]
    b = _run(Impairment(loss=0.3, jitter_s=0.02, reorder=0.1), n=2000, seed=9)[1]
    assert a == b


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"los": 0.1}, "unknown impairment key 'los'"),
        ({"loss": 1.5}, "loss must be a number in [0, 1]"),
        ({"loss": True}, "loss must be a number"),
        ({"delay_s": "fast"}, "delay_s must be a number"),
        ({"delay_s": float("nan")}, "delay_s must be a number of seconds"),
        ({"jitter_s": -1}, "jitter_s must be a number of seconds"),
    ],
)
def test_bad_tables_are_refused_with_the_key_named(table: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Impairment.from_mapping(table)
