"""The link emulator's delivery, loss and latency statistics match its profile (fixed seeds)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from vehicle_sim.config import LINKS_DIR, load_link_profiles
from vehicle_sim.link import LinkEmulator, LinkProfile


def _offer(
    profile: LinkProfile, rate_hz: float, seconds: float, seed: int = 0
) -> tuple[LinkEmulator[int], list[tuple[int, float, float]]]:
    """Offer frame k at k/rate; return (frame, sent, arrived) for every delivery, on a virtual clock."""
    link: LinkEmulator[int] = LinkEmulator(profile, np.random.default_rng(seed), start_s=0.0)
    arrivals: list[tuple[int, float, float]] = []
    sent_at: dict[int, float] = {}
    n = round(seconds * rate_hz)
    for k in range(n):
        t = k / rate_hz
        while (due := link.get_timer()) is not None and due <= t:
            arrivals += [(f, sent_at[f], due) for f in link.datagrams_to_send(due)]
        sent_at[k] = t
        link.send(k, t)
    while (due := link.get_timer()) is not None:
        arrivals += [(f, sent_at[f], due) for f in link.datagrams_to_send(due)]
    return link, arrivals


def _binomial_ok(count: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(count - n * p) <= sigmas * math.sqrt(max(n * p * (1 - p), 1.0))


def test_ideal_link_delivers_everything_at_once_in_order() -> None:
    _, arrivals = _offer(LinkProfile(), 100.0, 5.0)
    assert [f for f, _, _ in arrivals] == list(range(500))
    assert all(a == s for _, s, a in arrivals)


def test_an_ideal_link_draws_nothing_and_keeps_order_across_a_change_to_a_delayed_one() -> None:
    """The ideal link's shortcut (no random draws, no queue) must still deliver in arrival order
    when the profile turns delayed with datagrams passed but not yet taken, and back."""
    rng = np.random.default_rng(0)
    link: LinkEmulator[int] = LinkEmulator(LinkProfile(), rng, 0.0)
    state = rng.bit_generator.state
    link.send(1, 0.0)
    link.send(2, 0.1)
    assert rng.bit_generator.state == state and link.get_timer() == 0.0
    link.set_profile(LinkProfile(latency_s=0.05), 0.2)
    link.send(3, 0.2)
    link.set_profile(LinkProfile(), 0.21)
    assert link.get_timer() == 0.0  # 1 and 2 are still waiting to be taken, 3 arrives at 0.25
    link.send(4, 0.3)  # 3 is still in flight: through the queue, behind it
    assert link.datagrams_to_send(0.3) == [1, 2, 3, 4]
    link.send(5, 0.4)
    assert link.datagrams_to_send(0.4) == [5]
    assert link.counters["offered"] == link.counters["delivered"] == 5


@pytest.mark.parametrize("offered_hz", [20.0, 50.0, 200.0])
def test_rate_limit_passes_at_most_one_frame_per_period(offered_hz: float) -> None:
    link, arrivals = _offer(LinkProfile(rate_limit_hz=16.0), offered_hz, 20.0)
    slots = [math.floor(s * 16.0 + 1e-9) for _, s, _ in arrivals]
    assert len(slots) == len(set(slots))  # never two frames in one 1/16 s slot
    assert 0.97 * 16.0 * 20.0 <= len(arrivals) <= 16.0 * 20.0  # and every slot that was offered a frame carries one
    assert link.counters["dropped_rate"] + len(arrivals) == link.counters["offered"]


def test_iid_loss_fraction() -> None:
    link, arrivals = _offer(LinkProfile(loss=0.2), 100.0, 100.0, seed=3)
    n = link.counters["offered"]
    assert _binomial_ok(link.counters["dropped_loss"], n, 0.2)
    assert len(arrivals) == n - link.counters["dropped_loss"]


def test_gilbert_elliott_loss_rate_and_burst_length() -> None:
    p_gb, p_bg, loss_good, loss_bad = 0.02, 0.25, 0.01, 0.9
    link, arrivals = _offer(
        LinkProfile(ge_p_good_to_bad=p_gb, ge_p_bad_to_good=p_bg, ge_loss_good=loss_good, ge_loss_bad=loss_bad),
        200.0,
        200.0,
        seed=5,
    )
    n = link.counters["offered"]
    bad_share = p_gb / (p_gb + p_bg)
    expected_loss = bad_share * loss_bad + (1 - bad_share) * loss_good
    delivered = {f for f, _, _ in arrivals}
    lost = np.array([k not in delivered for k in range(n)])
    assert abs(lost.mean() - expected_loss) < 0.15 * expected_loss
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], lost.astype(int), [0])))))[::2]
    assert runs.mean() > 2.0  # bursty: i.i.d. loss at this rate would give runs of about 1.08


def test_latency_and_jitter_distribution() -> None:
    latency, jitter = 0.02, 0.01
    _, arrivals = _offer(LinkProfile(latency_s=latency, jitter_s=jitter), 50.0, 60.0, seed=7)
    delays = np.array([a - s for _, s, a in arrivals])
    n = len(delays)
    assert delays.min() >= latency - 1e-12 and delays.max() <= latency + jitter + 1e-12
    assert abs(delays.mean() - (latency + jitter / 2)) < 4 * jitter / math.sqrt(12 * n)
    assert abs(delays.std() - jitter / math.sqrt(12)) < 0.1 * jitter / math.sqrt(12)


def test_reordering_and_duplication() -> None:
    link, arrivals = _offer(
        LinkProfile(reorder_probability=0.1, reorder_delay_s=0.05, duplicate_probability=0.05), 100.0, 50.0, seed=9
    )
    frames = [f for f, _, _ in arrivals]
    n = link.counters["offered"]
    assert _binomial_ok(link.counters["duplicated"], n, 0.05)
    assert len(frames) == n + link.counters["duplicated"]
    inversions = sum(1 for a, b in itertools.pairwise(frames) if b < a)
    assert inversions > 0.05 * n


def test_blackouts_silence_the_link_for_their_duration() -> None:
    link, arrivals = _offer(LinkProfile(blackouts=((2.0, 3.0),)), 100.0, 8.0)
    sent = np.array([s for _, s, _ in arrivals])
    assert not np.any((sent >= 2.0) & (sent < 5.0))
    assert link.counters["dropped_blackout"] == 300


def test_live_profile_change() -> None:
    link: LinkEmulator[int] = LinkEmulator(LinkProfile(), np.random.default_rng(0), 0.0)
    link.send(1, 0.0)
    link.set_profile(LinkProfile(loss=1.0), 0.5)
    link.send(2, 0.6)
    link.set_profile(LinkProfile(blackouts=((0.0, 1.0),)), 1.0, restart_clock=True)
    link.send(3, 1.5)
    link.send(4, 2.5)
    assert link.datagrams_to_send(3.0) == [1, 4]
    assert link.counters["profile_changes"] == 2


@pytest.mark.parametrize("name", sorted(p.stem for p in LINKS_DIR.glob("*.toml")))
def test_shipped_profiles_load(name: str) -> None:
    uplink, downlink = load_link_profiles(name, Path())
    assert isinstance(uplink, LinkProfile) and isinstance(downlink, LinkProfile)
    assert {"ideal", "paper-16hz", "lossy-20", "bursty", "blackout-3s"} <= {p.stem for p in LINKS_DIR.glob("*.toml")}


def test_bad_profiles_are_refused() -> None:
    with pytest.raises(ValueError, match="loss must lie"):
        LinkProfile(loss=1.5)
    with pytest.raises(KeyError, match="unknown key 'los'"):
        LinkProfile.from_table({"los": 0.1})
