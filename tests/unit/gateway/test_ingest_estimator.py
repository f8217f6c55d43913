"""Gateway ingest (every rejection path), its frame conversion both ways, and the pose estimator."""

from __future__ import annotations

import bisect
import math
import struct
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gateway import gate_rows, kalman_rows
from gateway.estimator import MAX_MODEL_EXTRAPOLATION_S, EstimatorSettings, FleetEstimator, PoseEstimator
from gateway.frames import MocapAlignment, from_ned, to_ned
from gateway.held_motion import held_motion, held_turn
from gateway.ingest import FleetIngest, IngestSettings, Measurement, PoseIngest, Samples
from gateway.pose_wire import JSON_ENCODING, NATIVE_ENCODING, PoseRejected
from mhg_geometry.rotations import (
    FloatArray,
    quaternion_from_rotation,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    rotation_from_euler,
    rotation_from_quaternion,
)

NATIVE = struct.Struct("<BBBBIq3d4d")


def _effective(entry: tuple[float, FloatArray]) -> float:
    return entry[0]


def held_segments(history: Sequence[tuple[float, FloatArray]], t0: float, t1: float) -> list[tuple[float, FloatArray]]:
    """The oracle of the compiled look-ahead (gateway.held_motion.held_turn): (duration, value)
    pieces covering [t0, t1] when each value of ``history`` ((effective time, value), in time
    order) holds from its effective time until the next one's. Before the first effective time
    the first value holds (nothing older is known); empty if t1 <= t0 or no history."""
    if t1 <= t0 or not history:
        return []
    i = max(bisect.bisect_right(history, t0, key=_effective) - 1, 0)  # the last to take effect by t0
    pieces: list[tuple[float, FloatArray]] = []
    t = t0
    while t < t1:
        end = min(history[i + 1][0] if i + 1 < len(history) else math.inf, t1)
        if end > t:
            pieces.append((end - t, history[i][1]))
        t = end
        i += 1
        if i >= len(history):
            break
    return pieces


def _native(
    seq: int, t_s: float, p: list[float], q: list[float] | None = None, frame: int = 1, flags: int = 1
) -> bytes:
    return NATIVE.pack(1, flags, frame, 255, seq, round(t_s * 1e9), *p, *(q or [1.0, 0.0, 0.0, 0.0]))


angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@pytest.mark.parametrize("frame_id", [0, 1, 2])
@given(a=angles, p=st.lists(st.floats(-50, 50), min_size=3, max_size=3), yaw=st.floats(-180, 180))
def test_frame_conversion_round_trips(frame_id: int, a: tuple[float, float, float], p: list[float], yaw: float) -> None:
    align = MocapAlignment(yaw, np.array([1.0, -2.0, 0.5]))
    q = quaternion_from_rotation(rotation_from_euler(*a))
    p_m, q_m = from_ned(np.array(p), q, frame_id, align)
    p_back, q_back = to_ned(p_m, q_m, frame_id, align)
    np.testing.assert_allclose(p_back, p, atol=1e-9)
    np.testing.assert_allclose(rotation_from_quaternion(q_back), rotation_from_quaternion(q), atol=1e-9)


def test_z_up_and_y_up_axes_land_in_ned() -> None:
    up = 1.5
    np.testing.assert_allclose(to_ned(np.array([1.0, 2.0, up]), np.array([1.0, 0, 0, 0]), 1)[0], [1.0, -2.0, -up])
    np.testing.assert_allclose(to_ned(np.array([1.0, up, 3.0]), np.array([1.0, 0, 0, 0]), 2)[0], [1.0, 3.0, -up])
    east = to_ned(np.array([1.0, 0, 0]), np.array([1.0, 0, 0, 0]), 1, MocapAlignment(90.0))[0]
    np.testing.assert_allclose(east, [0.0, 1.0, 0.0], atol=1e-12)  # the lab's forward is east


def _ingest(**overrides: float | bool) -> PoseIngest:
    return PoseIngest(IngestSettings(**overrides))  # type: ignore[arg-type]


def test_a_good_pose_is_accepted_in_ned_with_its_age() -> None:
    ingest = _ingest()
    m = ingest.receive(_native(1, 10.0, [1.0, 2.0, 0.5]), NATIVE_ENCODING, 10.004)
    assert isinstance(m, Measurement)
    np.testing.assert_allclose(m.position_ned_m, [1.0, -2.0, -0.5])
    assert m.age_s == pytest.approx(0.004)


@pytest.mark.parametrize(
    ("payload", "encoding", "reason"),
    [
        (b"\x01" * 10, NATIVE_ENCODING, "malformed"),
        (b"{}", JSON_ENCODING, "malformed"),
        (b"x", "text/plain", "malformed"),
        (_native(1, 10.0, [math.nan, 0.0, 0.0]), NATIVE_ENCODING, "non_finite"),
        (_native(1, 10.0, [0.0, 0.0, 0.0], [1.1, 0.0, 0.0, 0.0]), NATIVE_ENCODING, "non_unit_quaternion"),
        (_native(1, 10.0, [0.0, 0.0, 0.0], flags=0), NATIVE_ENCODING, "untracked"),
        (_native(1, 10.5, [0.0, 0.0, 0.0]), NATIVE_ENCODING, "future"),
        (_native(1, 9.0, [0.0, 0.0, 0.0]), NATIVE_ENCODING, "stale"),
    ],
)
def test_each_rejection_is_returned_and_counted(payload: bytes, encoding: str, reason: str) -> None:
    ingest = _ingest()
    result = ingest.receive(payload, encoding, 10.004)
    assert isinstance(result, PoseRejected) and result.reason == reason
    assert ingest.counters == {reason: 1}


def test_reordered_and_repeated_poses_are_rejected() -> None:
    ingest = _ingest()
    assert isinstance(ingest.receive(_native(2, 10.000, [0, 0, 0]), NATIVE_ENCODING, 10.001), Measurement)
    for seq, t in ((1, 9.995), (2, 10.000)):
        result = ingest.receive(_native(seq, t, [0, 0, 0]), NATIVE_ENCODING, 10.002)
        assert isinstance(result, PoseRejected) and result.reason == "reordered"
    assert ingest.counters["reordered"] == 2


def test_an_unshared_clock_is_learnt_from_the_fastest_arrival() -> None:
    ingest = _ingest(shared_clock=False)
    ages = []
    for k, latency in enumerate([0.010, 0.006, 0.008]):
        result = ingest.receive(_native(k, 1000.0 + k * 0.005, [0, 0, 0]), NATIVE_ENCODING, 5.0 + k * 0.005 + latency)
        assert isinstance(result, Measurement)
        ages.append(result.age_s)
    assert ingest.clock_offset_s == pytest.approx(5.006 - 1000.0)
    assert ages[-1] == pytest.approx(0.002)  # 8 ms arrival minus the 6 ms floor


def _measure(t: float, p: np.ndarray) -> Measurement:
    return Measurement(0, t, t, p, np.array([1.0, 0.0, 0.0, 0.0]))


def test_velocity_converges_on_a_constant_velocity_track() -> None:
    est = PoseEstimator()
    rng = np.random.default_rng(0)
    v = np.array([0.5, -0.3, 0.1])
    velocities = []
    for k in range(800):
        t = k / 200
        est.update(_measure(t, v * t + rng.normal(0, 0.0005, 3)))
        estimate = est.predict(t)
        assert estimate is not None
        if k >= 400:
            velocities.append(estimate.velocity_ned_m_s)
    v_hat = np.array(velocities)
    np.testing.assert_allclose(v_hat.mean(axis=0), v, atol=0.01)
    raw_difference_std = 0.0005 * math.sqrt(2) * 200  # what differencing the poses would give
    assert np.all(v_hat.std(axis=0) < raw_difference_std / 2)
    assert estimate is not None
    np.testing.assert_allclose(estimate.position_ned_m, v * 799 / 200, atol=0.002)


def test_a_one_frame_outlier_is_skipped_and_a_real_jump_resets() -> None:
    est = PoseEstimator(EstimatorSettings(reset_after=5))
    for k in range(50):
        est.update(_measure(k / 200, np.zeros(3)))
    assert est.update(_measure(50 / 200, np.array([0.05, 0.0, 0.0]))).outcome == "outlier"
    after = est.predict(50 / 200)
    assert after is not None and np.linalg.norm(after.position_ned_m) < 1e-3
    assert est.update(_measure(51 / 200, np.zeros(3))).outcome == "accepted"  # ends the streak
    outcomes = [est.update(_measure((52 + k) / 200, np.array([0.3, 0.0, 0.0]))).outcome for k in range(5)]
    assert outcomes == ["outlier"] * 4 + ["reset"]
    moved = est.predict(56 / 200)
    assert moved is not None and moved.position_ned_m[0] == pytest.approx(0.3)
    assert est.counters["outlier"] == 5 and est.counters["reset"] == 1
    assert est.update(_measure(57 / 200, np.array([0.3, 0.0, 0.0]))).outcome == "accepted"


def test_prediction_extrapolates_to_when_the_setpoint_acts() -> None:
    est = PoseEstimator()
    for k in range(200):
        est.update(_measure(k / 200, np.array([k / 200, 0.0, 0.0])))
    ahead = est.predict(199 / 200 + 0.05)
    assert ahead is not None and ahead.position_ned_m[0] == pytest.approx(199 / 200 + 0.05, abs=1e-3)
    assert PoseEstimator().predict(0.0) is None
    assert est.update(_measure(0.5, np.zeros(3))).outcome == "outlier"  # older than the filter: refused


def test_one_future_stamped_pose_is_refused_and_poisons_nothing() -> None:
    ingest = _ingest(shared_clock=False)
    for k in range(10):
        assert isinstance(
            ingest.receive(_native(k, 1000.0 + k * 0.005, [0, 0, 0]), NATIVE_ENCODING, 5.0 + k * 0.005 + 0.004),
            Measurement,
        )
    spoofed = ingest.receive(_native(10, 2000.0, [0, 0, 0]), NATIVE_ENCODING, 5.054)  # 1000 s ahead
    assert isinstance(spoofed, PoseRejected) and spoofed.reason == "future"
    after = ingest.receive(_native(11, 1000.055, [0, 0, 0]), NATIVE_ENCODING, 5.059)
    assert isinstance(after, Measurement) and after.age_s == pytest.approx(0.0, abs=1e-6)
    assert ingest.clock_offset_s == pytest.approx(5.004 - 1000.0)


@pytest.mark.parametrize("shared_clock", [True, False])
def test_a_mocap_clock_that_restarts_is_followed_after_a_few_samples(shared_clock: bool) -> None:
    ingest = _ingest(shared_clock=shared_clock, stale_after_s=10.0)
    for k in range(5):
        assert isinstance(
            ingest.receive(_native(k, 9.0 + k * 0.005, [0, 0, 0]), NATIVE_ENCODING, 9.001 + k * 0.005), Measurement
        )
    outcomes = [
        ingest.receive(_native(100 + k, 1.0 + k * 0.005, [0, 0, 0]), NATIVE_ENCODING, 9.03 + k * 0.005)
        for k in range(8)
    ]
    assert [isinstance(o, PoseRejected) and o.reason == "reordered" for o in outcomes[:4]] == [True] * 4
    assert all(isinstance(o, Measurement) for o in outcomes[4:])  # re-anchored on the fifth
    assert ingest.counters["clock_restart"] == 1


def test_a_small_reordering_is_still_refused_however_long_it_lasts() -> None:
    ingest = _ingest()
    assert isinstance(ingest.receive(_native(1, 10.0, [0, 0, 0]), NATIVE_ENCODING, 10.001), Measurement)
    for k in range(10):
        result = ingest.receive(_native(2 + k, 9.99, [0, 0, 0]), NATIVE_ENCODING, 10.002)
        assert isinstance(result, PoseRejected) and result.reason == "reordered"
    assert ingest.counters["clock_restart"] == 0


def test_held_segments_cover_the_window_with_what_each_moment_flew() -> None:
    history = [(1.0, np.array([1.0])), (2.0, np.array([2.0])), (3.0, np.array([3.0]))]
    pieces = held_segments(history, 0.5, 2.5)
    assert [(d, float(v[0])) for d, v in pieces] == [(1.5, 1.0), (0.5, 2.0)]  # the first holds before 1.0
    assert [(d, float(v[0])) for d, v in held_segments(history, 3.5, 4.0)] == [(0.5, 3.0)]
    assert held_segments(history, 2.0, 2.0) == [] and held_segments([], 0.0, 1.0) == []


def test_held_turn_is_the_product_of_each_held_piece_in_time_order() -> None:
    """The compiled look-ahead against the pieces and quaternion products it replaces, on random
    histories (a prefix of empty slots, rates up to 3 rad/s) and windows before, across and after."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        known = int(rng.integers(0, 9))
        times = np.full(8, -np.inf)
        times[8 - known :] = np.sort(rng.uniform(0.0, 1.0, known))
        values = rng.normal(0.0, 1.5, (8, 3))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        t0 = float(rng.uniform(-0.2, 1.0))
        t1 = t0 + float(rng.choice([0.0, rng.uniform(0.0, 0.4)]))
        history = [(float(t), values[k]) for k, t in enumerate(times) if np.isfinite(t)]
        want = q.copy()
        for duration, rates in held_segments(history, t0, t1):
            want = quaternion_multiply(want, quaternion_from_rotation_vector(rates * duration))
        got = np.empty(4)
        held_turn(q, times, values, t0, t1, got)
        np.testing.assert_allclose(got, want, atol=1e-13)


def test_the_extrapolation_integrates_the_accelerations_in_flight() -> None:
    est = PoseEstimator()
    est.update(_measure(0.0, np.zeros(3)))
    est.set_acceleration(np.array([1.0, 0.0, 0.0]), effective_s=-1.0)  # acting already
    est.set_acceleration(np.array([-1.0, 0.0, 0.0]), effective_s=0.1)  # reaches the vehicle at 0.1 s
    ahead = est.predict(0.2)
    assert ahead is not None
    # +1 for 0.1 s, then -1 for 0.1 s: v back to 0, x = 0.5*0.01 + 0.1*0.1 - 0.5*0.01 = 0.01
    assert ahead.velocity_ned_m_s[0] == pytest.approx(0.0) and ahead.position_ned_m[0] == pytest.approx(0.01)


def test_held_motion_integrates_each_piece_exactly_and_nothing_before_the_first() -> None:
    history = [(1.0, np.array([1.0, 0.0, 0.0])), (2.0, np.array([-2.0, 0.0, 0.0])), (3.0, np.array([0.0, 0.0, 4.0]))]
    times = np.full((1, 8), -np.inf)
    values = np.zeros((1, 8, 3))
    times[0, -3:] = [t for t, _ in history]
    values[0, -3:] = [v for _, v in history]
    for t0, t1, at in ((0.5, 2.5, 2.5), (1.2, 1.7, 3.0), (2.5, 4.0, 5.0), (2.0, 2.0, 2.0), (-1.0, 0.9, 1.0)):
        p, v = np.empty((1, 3)), np.empty((1, 3))
        held_motion(np.array([0]), np.array([t0]), np.array([t1]), np.array([at]), times, values, p, v)
        pieces = held_segments(history, max(t0, 1.0), t1)  # nothing known before the first entry
        start = max(t0, 1.0)
        want_v, want_p, elapsed = np.zeros(3), np.zeros(3), 0.0
        for d, a in pieces:
            want_v += a * d
            want_p += a * d * (at - (start + elapsed + 0.5 * d))
            elapsed += d
        np.testing.assert_allclose(v[0], want_v, atol=1e-12)
        np.testing.assert_allclose(p[0], want_p, atol=1e-12)


def _accelerating(settings: EstimatorSettings, told: bool, steps: int = 400) -> np.ndarray:
    """A body accelerating at 2 m/s² along x from t = 0.5 s (its poses exact, at 200 Hz), the
    acceleration told to the filter (``told``) or not: the velocity error at each pose (m/s)."""
    est = PoseEstimator(settings)
    errors = []
    if told:
        est.set_acceleration(np.zeros(3), effective_s=-1.0)
    for k in range(steps):
        t = k / 200
        if told and k % 12 == 0:  # a setpoint every 60 ms, each taking effect 40 ms after it is sent
            est.set_acceleration(np.array([2.0 if t + 0.04 >= 0.5 else 0.0, 0.0, 0.0]), effective_s=t + 0.04)
        pushed = max(t - 0.5, 0.0)
        est.update(_measure(t, np.array([pushed**2, 0.0, 0.0])))
        estimate = est.predict(t)
        assert estimate is not None
        errors.append(estimate.velocity_ned_m_s[0] - 2.0 * pushed)
    return np.array(errors)


def test_the_filter_predicts_on_the_commanded_acceleration_without_the_constant_velocity_lag() -> None:
    settings = EstimatorSettings()
    lagging = _accelerating(settings, told=False)
    following = _accelerating(settings, told=True)
    assert np.abs(lagging[200:]).max() > 0.04  # a constant-velocity filter trails a ramp in velocity
    assert np.abs(following[200:]).max() < 0.2 * np.abs(lagging[200:]).max()
    off = _accelerating(EstimatorSettings(predict_on_commands=False), told=True)
    np.testing.assert_allclose(off, lagging, atol=1e-12)  # off: the told acceleration shapes only the look-ahead


def test_an_expected_acceleration_is_held_no_longer_than_the_model_is_trusted() -> None:
    est = PoseEstimator()
    est.set_acceleration(np.array([0.0, 0.0, 5.0]), effective_s=0.0)  # then the controller stops
    for k in range(200):
        est.update(_measure(k / 200, np.zeros(3)))  # the body stays where it is
    still = est.predict(199 / 200)
    assert still is not None and abs(still.velocity_ned_m_s[2]) < 0.01 and abs(still.position_ned_m[2]) < 1e-3


def _attitude_run(
    est: PoseEstimator, omega: np.ndarray, commanded: np.ndarray, noise_rad: float, steps: int = 400
) -> tuple[np.ndarray, np.ndarray]:
    """A body turning at ``omega`` (body axes) seen at 200 Hz with ``noise_rad`` of attitude noise,
    ``commanded`` told to the filter: the angle errors (rad) of the raw poses and of the filter."""
    rng = np.random.default_rng(3)
    est.set_rates(commanded, effective_s=-1.0)
    raw, filtered = [], []
    for k in range(steps):
        t = k / 200
        truth = quaternion_from_rotation_vector(omega * t)
        q = quaternion_multiply(truth, quaternion_from_rotation_vector(rng.normal(0.0, noise_rad, 3)))
        est.update(Measurement(0, t, t, np.zeros(3), q))
        estimate = est.predict(t)
        assert estimate is not None
        if k >= 100:
            raw.append(_angle(q, truth))
            filtered.append(_angle(estimate.q_wxyz_body_to_ned, truth))
    return np.array(raw), np.array(filtered)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation between two attitudes (rad), accurate near zero."""
    d = quaternion_multiply(a * np.array([1.0, -1.0, -1.0, -1.0]), b)
    return 2.0 * math.atan2(float(np.linalg.norm(d[1:])), abs(float(d[0])))


def test_the_attitude_filter_halves_the_noise_and_follows_the_commanded_turn_without_lag() -> None:
    omega = np.array([0.0, 0.5, 0.2])  # a steady turn, as the figure-8's rates are for tens of ms
    raw, filtered = _attitude_run(PoseEstimator(), omega, omega, math.radians(0.2))
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    # alpha = 1 - exp(-5 ms / 10 ms): the noise's rms falls by sqrt(alpha / (2 - alpha)) = 0.49
    assert rms(filtered) < 0.6 * rms(raw)
    _, lagging = _attitude_run(PoseEstimator(), omega, np.zeros(3), 0.0)  # exact poses, no rates told
    keep = math.exp(-0.005 / 0.01)  # each pose's step keeps this share of the filter's lag
    lag_s = 0.005 * keep / (1.0 - keep)  # a first-order filter's steady lag behind a ramp, in time
    assert lagging.mean() == pytest.approx(float(np.linalg.norm(omega)) * lag_s, rel=0.01)
    _, exact = _attitude_run(PoseEstimator(), omega, omega, 0.0)
    assert exact.max() < 1e-6  # with the right rates the filter adds no error of its own


def test_the_attitude_filter_restarts_at_the_pose_after_a_gap_or_a_reset_and_can_be_off() -> None:
    est = PoseEstimator()
    level, tilted = np.array([1.0, 0.0, 0.0, 0.0]), quaternion_from_rotation_vector(np.array([0.3, 0.0, 0.0]))
    est.update(Measurement(0, 0.0, 0.0, np.zeros(3), level))
    est.update(Measurement(0, 0.005, 0.005, np.zeros(3), tilted))
    pulled = est.predict(0.005)
    assert pulled is not None and 0.05 < _angle(pulled.q_wxyz_body_to_ned, level) < 0.25  # part of the way
    est.update(Measurement(0, 0.2, 0.2, np.zeros(3), level))  # 195 ms later: the filter restarts there
    restarted = est.predict(0.2)
    assert restarted is not None and _angle(restarted.q_wxyz_body_to_ned, level) < 1e-9
    off = PoseEstimator(EstimatorSettings(attitude_time_constant_s=0.0))
    off.update(Measurement(0, 0.0, 0.0, np.zeros(3), level))
    off.update(Measurement(0, 0.005, 0.005, np.zeros(3), tilted))
    raw = off.predict(0.005)
    assert raw is not None and _angle(raw.q_wxyz_body_to_ned, tilted) < 1e-9


def test_commanded_rates_are_held_from_their_effective_times_in_order() -> None:
    est = PoseEstimator()
    est.set_rates(np.array([1.0, 0.0, 0.0]), effective_s=1.0)
    est.set_rates(np.array([2.0, 0.0, 0.0]), effective_s=0.5)  # the latency shrank: held from 1.0, not before
    est.update(Measurement(0, 0.5, 0.5, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
    # From the pose at 0.5 to 1.5: the first (the oldest known) before 1.0, the second from 1.0: 0.5 + 1.0 rad about x.
    ahead = est.look_ahead(0.5, 1.5)
    assert ahead is not None
    np.testing.assert_allclose(ahead.q_wxyz_body_to_ned, [math.cos(0.75), math.sin(0.75), 0.0, 0.0], atol=1e-15)
    # Turned past a half turn, w would be negative: the same attitude comes out with w >= 0, unit.
    ahead = est.look_ahead(0.5, 2.75)  # 0.5 + 3.5 rad
    assert ahead is not None
    np.testing.assert_allclose(ahead.q_wxyz_body_to_ned, [-math.cos(2.0), -math.sin(2.0), 0.0, 0.0], atol=1e-15)
    assert ahead.q_wxyz_body_to_ned @ ahead.q_wxyz_body_to_ned == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("predict_on_commands", [True, False])
def test_the_compiled_fused_update_is_the_numpy_update_bit_for_bit(
    predict_on_commands: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Four bodies on noisy tracks with commanded accelerations, now and then an outlier, a late
    pose or a body left out: each frame through FleetEstimator.update with the compiled common
    path (gateway/kalman_rows.py) and with the numpy path alone gives the same state and outcomes,
    to the last bit, and the compiled path takes most frames."""
    settings = EstimatorSettings(predict_on_commands=predict_on_commands)
    fast, slow = FleetEstimator(settings, 4), FleetEstimator(settings, 4)
    compiled = kalman_rows.fuse_rows
    taken: list[bool] = []

    def numpy_only(*args: object) -> bool:
        return False

    def counted(*args: object) -> bool:
        taken.append(bool(compiled(*args)))
        return taken[-1]

    rng = np.random.default_rng(11)
    for k in range(600):
        t = 0.005 * k
        rows = np.array([r for r in range(4) if rng.random() > 0.05], dtype=np.int64)
        capture = np.full(len(rows), t)
        if k % 97 == 50:
            capture[:1] -= 0.02  # a late pose: not newer than the last
        position = np.column_stack([np.sin(t + rows), np.cos(2 * t + rows), -0.5 - 0.1 * t + 0 * rows])
        position = position + rng.normal(0.0, 2e-4, position.shape)
        if k % 83 == 40:
            position[-1:] += 0.5  # an outlier
        q = np.tile([1.0, 0.0, 0.0, 0.0], (len(rows), 1))
        commanded = rng.normal(0.0, 0.3, (4, 3))
        results = []
        for estimator, path in ((fast, counted), (slow, numpy_only)):
            monkeypatch.setattr(kalman_rows, "fuse_rows", path)
            results.append(estimator.update(rows, capture, position, q, t + 0.004))
            if k % 10 == 0:
                for r in range(4):
                    estimator.set_acceleration(r, commanded[r], t)
        np.testing.assert_array_equal(results[0][0], results[1][0])
        np.testing.assert_array_equal(results[0][1], results[1][1])
        np.testing.assert_array_equal(fast._state, slow._state)
        np.testing.assert_array_equal(fast.q_filtered, slow.q_filtered)
    assert [fast.counters(r) for r in range(4)] == [slow.counters(r) for r in range(4)]
    assert 0.8 * len(taken) < sum(taken) < len(taken)  # most frames compiled, some not


def test_the_compiled_prediction_is_numpys_arithmetic_bit_for_bit() -> None:
    """FleetEstimator.predict (gateway/kalman_rows.predict_row) against its arithmetic written in
    numpy, as it was before it was compiled: bodies on tracks with commanded accelerations held,
    predicted before, inside and beyond the model's trusted look-ahead."""
    estimator = FleetEstimator(EstimatorSettings(), 3)
    rng = np.random.default_rng(5)
    for k in range(200):
        t = 0.005 * k
        rows = np.arange(3)
        position = np.column_stack([np.sin(t + rows), np.cos(2 * t + rows), -0.5 + 0 * rows])
        level = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
        estimator.update(rows, np.full(3, t), position + rng.normal(0.0, 2e-4, (3, 3)), level, t)
        if k % 12 == 0:
            for r in range(3):
                estimator.set_acceleration(r, rng.normal(0.0, 0.5, 3), t + 0.03)
        for row in range(3):
            for ahead in (0.0, 0.01, 0.07, 0.4):
                at = t + ahead
                t_pose = float(estimator.capture_s[row])
                lead = min(at - t_pose, MAX_MODEL_EXTRAPOLATION_S)
                moved_p, moved_v = np.empty((1, 3)), np.empty((1, 3))
                held_motion(np.array([row]), np.array([t_pose]), np.array([t_pose + lead]), np.array([at]),
                            estimator.accel_times, estimator.accel_values, moved_p, moved_v)  # fmt: skip
                expected_p = estimator.position[row] + estimator.velocity[row] * (at - t_pose) + moved_p[0]
                expected_v = estimator.velocity[row] + moved_v[0]
                got = estimator.predict(row, at)
                assert got is not None
                np.testing.assert_array_equal(got.position_ned_m, expected_p)
                np.testing.assert_array_equal(got.velocity_ned_m_s, expected_v)
                np.testing.assert_array_equal(got.q_wxyz_body_to_ned, estimator.q_filtered[row])


@pytest.mark.parametrize("shared_clock", [True, False])
def test_the_compiled_clean_gate_is_the_numpy_gate_bit_for_bit(
    shared_clock: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Three vehicles, one turned by its alignment, through FleetIngest.receive with the compiled
    clean path (gateway/gate_rows.py) and with the numpy path alone: frames with NaNs, a
    non-unit quaternion, an untracked body, a repeated, a future and a stale capture, and a mocap
    clock that restarts give the same accepted poses, rejections, counters and learnt clocks, to
    the last bit; the compiled path takes most frames."""
    alignments = [
        MocapAlignment(),
        MocapAlignment(yaw_offset_deg=30.0, origin_ned_m=np.array([1.0, 2.0, 0.0])),
        MocapAlignment(),
    ]
    settings = IngestSettings(shared_clock=shared_clock, offset_window=20)
    fast, slow = FleetIngest(settings, alignments), FleetIngest(settings, alignments)
    compiled = gate_rows.clean_rows
    taken: list[bool] = []

    def counted(*args: object) -> bool:
        taken.append(bool(compiled(*args)))
        return taken[-1]

    rng = np.random.default_rng(5)
    capture_ns, restart = 10**9, 0
    for k in range(400):
        capture_ns += 5_000_000
        if k == 300:
            restart = -(10**12)  # the mocap host's clock starts again far back
        stamp = capture_ns + restart
        if k % 61 == 30:
            stamp -= 5_000_000  # a repeated capture time
        now = stamp * 1e-9 + rng.uniform(0.001, 0.004)
        if not shared_clock:
            now += 7.0  # the mocap's clock 7 s behind the gateway's
        if k % 67 == 33:
            now += 0.2  # arrives stale
        if k % 71 == 35:
            now -= 0.5  # a capture stamped in the future
        rows = np.array([r for r in range(3) if rng.random() > 0.1], dtype=np.int64)
        q = rng.normal(size=(len(rows), 4))
        q /= np.linalg.norm(q, axis=1)[:, None]
        p = rng.normal(size=(len(rows), 3))
        valid = np.ones(len(rows), dtype=bool)
        if k % 53 == 20 and len(rows):
            p[0, 1] = np.nan
        if k % 59 == 25 and len(rows):
            q[-1] *= 1.01
        if k % 47 == 10 and len(rows):
            valid[0] = False
        samples = Samples(rows, k, stamp, 1, p, q, valid)
        monkeypatch.setattr(gate_rows, "clean_rows", counted)
        a, rejected_a = fast.receive(samples, now)
        monkeypatch.setattr(gate_rows, "clean_rows", lambda *args: False)
        b, rejected_b = slow.receive(samples, now)
        for name in ("rows", "capture_s", "position_ned_m", "q_wxyz_frd_to_ned"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert [(r, e.reason, str(e)) for r, e in rejected_a] == [(r, e.reason, str(e)) for r, e in rejected_b]
    assert [fast.counters(r) for r in range(3)] == [slow.counters(r) for r in range(3)]
    assert [fast.clock_offset_s(r) for r in range(3)] == [slow.clock_offset_s(r) for r in range(3)]
    assert slow.counters(0)["clock_restart"] == 1
    assert 0.6 * len(taken) < sum(taken) < len(taken)
