"""The simulated source's statistics match its configuration within sampling error (fixed seeds)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest

from mhg_geometry.rotations import rotation_from_quaternion
from mocap.frames import WorldFrame, pose_from_ned
from mocap.pose import PoseSample
from mocap.sim_source import SimSourceParams, SimulatedMocap
from tests.support.truth import circle_truth

CLEAN = SimSourceParams.perfect()


def _drive(
    params: SimSourceParams,
    duration_s: float,
    seed: int = 0,
    truth_hz: float = 1000.0,
    truth_delay_s: Callable[[int], float] | None = None,
) -> tuple[SimulatedMocap, list[tuple[float, PoseSample]]]:
    """Feed circle truth at truth_hz on a virtual clock, delivering frames exactly when due; truth
    sample k arrives ``truth_delay_s(k)`` after its instant (none: at it), in order."""
    core = SimulatedMocap(params, ["cf1"], np.random.default_rng(seed))
    out: list[tuple[float, PoseSample]] = []
    steps = round(duration_s * truth_hz)
    arrival = -math.inf
    for k in range(steps + 1):
        t = k / truth_hz
        arrival = max(arrival, t + (truth_delay_s(k) if truth_delay_s is not None else 0.0))
        while (due := core.get_timer()) is not None and due < arrival:
            out += [(due, s) for frame in core.frames_to_send(due) for s in frame.samples()]
        core.receive_truth("cf1", circle_truth(k, t), arrival)
        out += [(arrival, s) for frame in core.frames_to_send(arrival) for s in frame.samples()]
    return core, out


def _truth_in_frame(sample: PoseSample) -> tuple[np.ndarray, np.ndarray]:
    truth = circle_truth(0, sample.capture_time_ns * 1e-9)
    return pose_from_ned(truth.position_ned_m, truth.q_wxyz_frd_to_ned, sample.frame)


def _within(observed: float, expected: float, std_error: float, sigmas: float = 4.0) -> bool:
    return abs(observed - expected) <= sigmas * std_error


@pytest.mark.parametrize("rate", [50.0, 200.0, 360.0])
def test_clean_source_publishes_every_frame_at_the_rate_without_error(rate: float) -> None:
    _, out = _drive(dataclasses.replace(CLEAN, rate_hz=rate), 2.0)
    assert len(out) == 2_000_000_000 // round(1e9 / rate) + 1  # instants 0, T, 2T, ... up to 2 s
    seqs = [s.seq for _, s in out]
    assert seqs == list(range(len(out)))
    gaps = np.diff([s.capture_time_ns for _, s in out])
    assert np.all(np.abs(gaps - 1e9 / rate) <= 1)  # ns rounding of the period
    for _, s in out:
        p, q = _truth_in_frame(s)
        np.testing.assert_allclose(s.position_m, p, atol=1e-6)
        np.testing.assert_allclose(rotation_from_quaternion(s.q_wxyz), rotation_from_quaternion(q), atol=1e-6)


def test_position_and_orientation_noise_match_their_standard_deviations() -> None:
    sigma_p, sigma_q = 0.0005, math.radians(0.3)
    _, out = _drive(
        dataclasses.replace(CLEAN, position_noise_std_m=sigma_p, orientation_noise_std_rad=sigma_q), 20.0, seed=3
    )
    errors, angles = [], []
    for _, s in out:
        p, q = _truth_in_frame(s)
        errors.append(s.position_m - p)
        relative = rotation_from_quaternion(q).T @ rotation_from_quaternion(s.q_wxyz)
        angles.append(math.acos(max(-1.0, min(1.0, (np.trace(relative) - 1) / 2))))
    errors_a = np.array(errors)
    n = len(errors_a)
    for axis in range(3):
        assert _within(float(np.std(errors_a[:, axis])), sigma_p, sigma_p / math.sqrt(2 * n))
    # A rotation vector with N(0, s^2) per axis has mean squared angle 3 s^2.
    rms_per_axis = math.sqrt(np.mean(np.square(angles)) / 3)
    assert _within(rms_per_axis, sigma_q, sigma_q / math.sqrt(6 * n))
    assert abs(float(np.mean(errors_a))) < 4 * sigma_p / math.sqrt(3 * n)


def test_latency_is_fixed_plus_uniform_jitter() -> None:
    latency, jitter = 0.004, 0.002
    _, out = _drive(dataclasses.replace(CLEAN, latency_s=latency, jitter_s=jitter), 20.0, seed=5)
    delays = np.array([release - s.capture_time_ns * 1e-9 for release, s in out])
    n = len(delays)
    assert delays.min() >= latency - 1e-9
    assert delays.max() <= latency + jitter + 1e-9
    assert _within(float(delays.mean()), latency + jitter / 2, jitter / math.sqrt(12 * n))
    assert _within(float(delays.std()), jitter / math.sqrt(12), jitter / math.sqrt(12) / math.sqrt(n / 2) * 1.2)
    assert all(b[0] >= a[0] for a, b in itertools.pairwise(out))  # never reordered


def test_delivery_keeps_the_capture_clock_whatever_the_truth_delay() -> None:
    """Truth that reaches the mocap 0.5-3.5 ms after its instant, varying sample to sample (a
    loaded simulator): the frames still leave latency + U(0, jitter) after their capture, plus
    the smallest truth delay, so they stay a period apart and never bunch."""
    latency, jitter, least = 0.004, 0.001, 0.0005
    delays_in = np.random.default_rng(3).uniform(least, least + 0.003, 20_001)
    params = dataclasses.replace(CLEAN, latency_s=latency, jitter_s=jitter)
    core, out = _drive(params, 20.0, seed=5, truth_delay_s=lambda k: float(delays_in[k]))
    settled = out[40:]  # from 0.2 s on: the first samples' delays are all the clock has seen
    delays = np.array([release - s.capture_time_ns * 1e-9 for release, s in settled])
    assert delays.min() >= latency + least - 1e-9
    assert delays.max() <= latency + jitter + least + 1e-4  # the window's least delay is within 0.1 ms of 0.5 ms
    gaps = np.diff([release for release, _ in settled])
    assert gaps.min() >= 0.005 - jitter - 1e-4
    assert core.counters["frames_late"] == 0


def test_a_frame_whose_truth_comes_after_its_delivery_time_leaves_at_once_and_is_counted() -> None:
    """The simulator stalls 30 ms (truth 2000-2029 arrive together at 2.033 s): the frames of
    those instants cannot leave before their truth, so they go as it comes, in order, counted."""
    latency = 0.004
    stalled = lambda k: (2.033 - k / 1000.0) if 2000 <= k < 2030 else 0.0  # noqa: E731
    core, out = _drive(dataclasses.replace(CLEAN, latency_s=latency), 4.0, truth_delay_s=stalled)
    late = [(release, s) for release, s in out if release - s.capture_time_ns * 1e-9 > latency + 1e-9]
    assert {s.capture_time_ns for _, s in late} == {round(t * 1e6) for t in range(2000, 2030, 5)}
    assert all(release == 2.033 for release, _ in late)
    assert core.counters["frames_late"] == len(late) == 6
    assert all(b[0] >= a[0] for a, b in itertools.pairwise(out))  # never reordered


def test_dropouts_are_iid_at_the_configured_probability() -> None:
    p = 0.05
    core, out = _drive(dataclasses.replace(CLEAN, dropout_probability=p), 30.0, seed=7)
    captured = core.counters["frames_captured"]
    dropped = core.counters["frames_dropped"]
    assert dropped + len(out) == captured
    assert _within(dropped / captured, p, math.sqrt(p * (1 - p) / captured))
    seqs = [s.seq for _, s in out]
    assert seqs[-1] + 1 == captured  # frame numbers count the lost frames too


def test_occlusions_come_in_bursts_of_the_configured_rate_and_length() -> None:
    rate, mean = 1.0, 0.2
    params = dataclasses.replace(CLEAN, occlusion_rate_per_s=rate, occlusion_mean_duration_s=mean)
    core, out = _drive(params, 300.0, seed=11, truth_hz=200.0)
    invalid = np.array([not s.valid for _, s in out])
    expected = rate * mean / (1 + rate * mean)
    bursts = int(np.sum(np.diff(invalid.astype(int)) == 1))
    assert _within(float(invalid.mean()), expected, expected * math.sqrt(2 / max(1, bursts)))
    assert _within(bursts / 300.0, rate / (1 + rate * mean), math.sqrt(bursts) / 300.0)
    assert core.counters["bodies_occluded"] == int(invalid.sum())


def test_occluded_frames_can_be_withheld_instead() -> None:
    params = dataclasses.replace(CLEAN, occlusion_rate_per_s=2.0, occlusion_mean_duration_s=0.2, report_occluded=False)
    core, out = _drive(params, 20.0, seed=2)
    assert all(s.valid for _, s in out)
    assert len(out) + core.counters["bodies_occluded"] == core.counters["frames_captured"]


def test_outliers_jump_by_the_configured_magnitude_for_one_frame() -> None:
    p, magnitude = 0.01, 0.05
    core, out = _drive(dataclasses.replace(CLEAN, outlier_probability=p, outlier_magnitude_m=magnitude), 30.0, seed=13)
    jumps = [float(np.linalg.norm(s.position_m - _truth_in_frame(s)[0])) for _, s in out]
    flagged = [j for j in jumps if j > 1e-6]
    assert len(flagged) == core.counters["outliers_injected"]
    np.testing.assert_allclose(flagged, magnitude, rtol=1e-9)
    n = len(out)
    assert _within(len(flagged) / n, p, math.sqrt(p * (1 - p) / n))


def test_same_seed_same_frames_other_seed_other_frames() -> None:
    params = SimSourceParams()
    _, a = _drive(params, 3.0, seed=21)
    _, b = _drive(params, 3.0, seed=21)
    _, c = _drive(params, 3.0, seed=22)
    assert [(t, s.position_m.tolist()) for t, s in a] == [(t, s.position_m.tolist()) for t, s in b]
    assert [s.position_m.tolist() for _, s in a] != [s.position_m.tolist() for _, s in c]


def test_y_up_frame() -> None:
    _, out = _drive(dataclasses.replace(CLEAN, frame=WorldFrame.Y_UP), 0.5)
    assert all(s.frame is WorldFrame.Y_UP for _, s in out)
    assert all(s.position_m[1] == pytest.approx(1.0) for _, s in out)  # 1 m up is +y


def test_truth_gaps_and_reordered_truth_produce_no_frames_inside_them() -> None:
    core = SimulatedMocap(CLEAN, ["cf1"], np.random.default_rng(0))
    core.receive_truth("cf1", circle_truth(0, 0.0), 0.0)
    core.receive_truth("cf1", circle_truth(1, 0.5), 0.5)  # a 0.5 s hole in the truth
    core.receive_truth("cf1", circle_truth(2, 0.4), 0.5)  # older than the last one
    core.receive_truth("ghost", circle_truth(3, 0.6), 0.6)
    out = core.frames_to_send(1.0)
    assert [f.capture_time_ns for f in out] == [0, 500_000_000]  # the instants on a truth sample
    assert core.counters["truth_gap_frames_skipped"] == 99  # every instant inside the hole
    assert core.counters["truth_not_increasing"] == 1
    assert core.counters["truth_unknown_body"] == 1


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="rate_hz = 400"):
        SimSourceParams(rate_hz=400.0)
    with pytest.raises(ValueError, match="dropout_probability"):
        SimSourceParams(dropout_probability=1.0)


def test_a_fleet_is_captured_in_one_frame_per_instant_each_body_at_its_own_truth() -> None:
    bodies = [f"cf{i}" for i in range(5)]
    core = SimulatedMocap(CLEAN, bodies, np.random.default_rng(0))
    frames = []
    for k in range(201):  # 1 s of truth at 200 Hz; each body on its own circle, bodies in turn
        t = k / 200.0
        for i, body in enumerate(bodies):
            core.receive_truth(body, circle_truth(k, t, radius_m=1.0 + i), t)
        frames += core.frames_to_send(t)
    assert len(frames) == 201 and frames[0].names == ("cf0",)  # the others had no truth yet at t = 0
    assert all(f.names == tuple(bodies) for f in frames[1:])
    for f in frames[::50]:
        for i, s in enumerate(f.samples()):
            truth = circle_truth(0, f.capture_time_ns * 1e-9, radius_m=1.0 + i)
            p, _ = pose_from_ned(truth.position_ned_m, truth.q_wxyz_frd_to_ned, f.frame)
            np.testing.assert_allclose(s.position_m, p, atol=1e-9)


def test_a_body_whose_truth_stops_does_not_hold_up_the_others() -> None:
    core = SimulatedMocap(CLEAN, ["alive", "dead"], np.random.default_rng(0))
    frames = []
    for k in range(100):
        t = k / 200.0
        core.receive_truth("alive", circle_truth(k, t), t)
        if t < 0.1:
            core.receive_truth("dead", circle_truth(k, t), t)
        frames += core.frames_to_send(t)
    late = [f for f in frames if f.capture_time_ns > 0.2e9]
    assert late and all(f.names == ("alive",) for f in late)
    assert len(frames) >= 99 - round(CLEAN.max_truth_gap_s * 200)  # held at most max_truth_gap_s


def test_a_body_two_samples_ahead_of_another_is_still_interpolated_exactly() -> None:
    core = SimulatedMocap(CLEAN, ["fast", "slow"], np.random.default_rng(0))
    frames = []
    for k in range(60):  # truth at 400 Hz; "slow"'s arrive three samples after "fast"'s
        t = k / 400.0
        core.receive_truth("fast", circle_truth(k, t), t)
        if k >= 3:
            core.receive_truth("slow", circle_truth(k - 3, (k - 3) / 400.0, radius_m=2.0), t)
        frames += core.frames_to_send(t)
    assert core.counters["truth_history_missed"] == 0
    early = [f for f in frames if f.names == ("fast",)]  # captured before "slow" had sent any truth
    assert [f.capture_time_ns for f in early] == [0, 5_000_000]
    for f in frames[len(early) :]:
        assert f.names == ("fast", "slow")
        truth = circle_truth(0, f.capture_time_ns * 1e-9)
        np.testing.assert_allclose(
            f.positions_m[0], pose_from_ned(truth.position_ned_m, truth.q_wxyz_frd_to_ned, f.frame)[0], atol=1e-9
        )
