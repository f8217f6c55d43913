"""sim/truth: vehicle_sim's encoder, the layout written out from docs/wire.md (tests/support/truth.py)
and mocap's decoder agree, and a bad frame is refused with a reason."""

from __future__ import annotations

import numpy as np
import pytest

from mocap.errors import PoseDecodeError
from mocap.sim_source import SimSourceParams, SimulatedMocap
from mocap.wire import TRUTH_HEADER, decode_truth_frame
from tests.support.truth import circle_truth, encode_truth
from vehicle_sim.io.runner import TruthEncoder
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec


def test_the_documented_layout_decodes_to_each_vehicles_row() -> None:
    samples = {"cf1": circle_truth(7, 1.25), "vehicle12": circle_truth(7, 1.25, radius_m=2.0)}
    frame = decode_truth_frame(encode_truth(samples))
    assert (frame.seq, frame.sim_time_ns, frame.names) == (7, 1_250_000_000, ("cf1", "vehicle12"))
    for name, want in samples.items():
        got = frame.sample(name)
        assert got is not None and got.armed and not got.landed
        np.testing.assert_array_equal(got.position_ned_m, want.position_ned_m)
        np.testing.assert_array_equal(got.q_wxyz_frd_to_ned, want.q_wxyz_frd_to_ned)
        assert got.thrust_n == want.thrust_n
    assert frame.sample("ghost") is None


def test_vehicle_sims_frame_is_what_mocap_reads() -> None:
    specs = [
        VehicleSpec(
            f"vehicle{i + 1}", preset("iris"), np.array([0.0, 2.0 * i, 0.0]), i + 1, 14580 + i, ("127.0.0.1", 14540 + i)
        )
        for i in range(3)
    ]
    sim = Simulation(specs, SimSettings(), 0.0)
    sim.advance(0.5)
    frame = decode_truth_frame(TruthEncoder([s.name for s in specs]).encode(41, sim))
    assert frame.names == ("vehicle1", "vehicle2", "vehicle3") and frame.seq == 41
    assert frame.sim_time_ns == round(sim.time_s * 1e9)
    for i in range(3):
        truth, got = sim.truth(i), frame.sample(f"vehicle{i + 1}")
        assert got is not None and got.landed == truth.landed and got.armed == truth.armed
        np.testing.assert_array_equal(got.position_ned_m, truth.position_ned_m)
        np.testing.assert_array_equal(got.motor_speeds_rad_s, truth.rotor_speed_rad_s)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:10], "shorter than its 16-byte header"),
        (lambda b: b"\x02" + b[1:], "version 2"),
        (lambda b: b[:-8], "expected"),
        (
            lambda b: b[: TRUTH_HEADER.size + 24] + np.float64(np.nan).tobytes() + b[TRUTH_HEADER.size + 32 :],
            "non-finite",
        ),
        (lambda b: b[: TRUTH_HEADER.size] + b"\xff" + b[TRUTH_HEADER.size + 1 :], "not UTF-8"),
    ],
)
def test_a_bad_frame_is_refused_with_its_reason(mutate: object, reason: str) -> None:
    good = encode_truth({"cf1": circle_truth(0, 0.0)})
    with pytest.raises(PoseDecodeError, match=reason):
        decode_truth_frame(mutate(good))  # type: ignore[operator]


def test_a_frame_moves_every_body_as_one_sample_each_would() -> None:
    bodies = ["a", "b", "c"]
    exact = SimSourceParams(
        position_noise_std_m=0.0, orientation_noise_std_rad=0.0, jitter_s=0.0, dropout_probability=0.0,
        occlusion_rate_per_s=0.0, outlier_probability=0.0,
    )  # fmt: skip
    by_frame, by_body = (SimulatedMocap(exact, bodies, np.random.default_rng(1)) for _ in range(2))
    out_frame, out_body = [], []
    for k in range(400):
        t = k / 1000.0
        truths = [circle_truth(k, t, radius_m=1.0 + i) for i in range(3)]
        p = np.array([s.position_ned_m for s in truths])
        q = np.array([s.q_wxyz_frd_to_ned for s in truths])
        by_frame.receive_states(["c", "a", "b", "ghost"], truths[0].sim_time_ns, p[[2, 0, 1, 0]], q[[2, 0, 1, 0]], t)
        for body, truth in zip(bodies, truths, strict=True):
            by_body.receive_truth(body, truth, t)
        out_frame += by_frame.frames_to_send(t)
        out_body += by_body.frames_to_send(t)
    assert len(out_frame) > 50 and all(f.names == ("a", "b", "c") for f in out_frame)
    # Fed one body at a time the source may capture before the others are known (its first
    # frame holds "a" only); from then on both give the same frames.
    whole = {g.capture_time_ns: g for g in out_body if g.names == ("a", "b", "c")}
    assert len(whole) >= len(out_frame) - 1
    for f in out_frame:
        if f.capture_time_ns in whole:
            np.testing.assert_array_equal(f.positions_m, whole[f.capture_time_ns].positions_m)
    assert by_frame.counters["truth_unknown_body"] == 400
