"""Benchmark the gateway's per-pose work: decoding per body vs per frame, and the frame maths.

Prints JSON Lines (DESIGN.md section 7), one record per figure, medians over ``--repeats``:
  decode_us_per_body            n = 1, 10, 100: one native frame decoded, indexed and split into
                                rows, per body
  baseline_us_per_body_decode   one 72-byte per-body pose decoded (the per-body path: n samples
                                for n bodies), timed in the same run
  ratio_frame_over_per_body     decode_us_per_body / baseline_us_per_body_decode
  to_ned_us                     one pose from z_up to NED with a lab yaw (gateway.frames.to_ned)
  yaw_us, baseline_us_generic_yaw, ratio_yaw_over_generic
                                one quaternion's yaw by yaw_from_quaternion, and by the generic
                                euler_from_rotation(rotation_from_quaternion(q)) it replaced
  ingest_us                     a whole row through PoseIngest.receive_wire (checks, clock, to_ned)
  estimator_us                  n = 1, 100: one FleetEstimator.update of a frame's n rows (the
                                position filter predicting on the held expected accelerations, and
                                the attitude filter on the held commanded rates)
  baseline_us_estimator_raw_attitude, ratio_estimator_over_raw_attitude
                                the same with the attitude filter off (attitude_time_constant_s 0)
  baseline_us_estimator_constant_velocity, ratio_estimator_over_constant_velocity
                                the same with the constant-velocity prediction (predict_on_commands off)
Run: python bench/pose_path.py [--repeats N]
"""

from __future__ import annotations

import argparse
import platform
import sys
from collections.abc import Callable

import numpy as np

from gateway.estimator import EstimatorSettings, FleetEstimator
from gateway.frame_wire import decode_native_frame
from gateway.frames import MocapAlignment, to_ned
from gateway.ingest import IngestSettings, PoseIngest
from gateway.pose_wire import decode_native
from mhg_geometry.rotations import euler_from_rotation, rotation_from_quaternion, yaw_from_quaternion
from mocap.frame import MocapFrame
from mocap.frame_wire import encode_frame
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import encode_native
from stack.bench_output import emitter, time_us

_emit = emitter("pose_path")


def _median_us(call: Callable[[], object], repeats: int, per: int = 1) -> float:
    return float(np.median(time_us(call, repeats, per)))


def _frame(n: int, rng: np.random.Generator) -> MocapFrame:
    q = rng.normal(size=(n, 4))
    return MocapFrame(
        7,
        10**12,
        WorldFrame.Z_UP,
        tuple(f"cf{i}" for i in range(n)),
        rng.normal(size=(n, 3)),
        q / np.linalg.norm(q, axis=1)[:, None],
        np.ones(n, dtype=np.bool_),
        np.full(n, 255, dtype=np.uint8),
    )


def main(argv: list[str] | None = None) -> int:
    """Run every case and print its records."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args(argv)
    context = {"python": platform.python_version(), "numpy": np.__version__}
    rng = np.random.default_rng(1)

    one = _frame(1, rng).samples()[0]
    single = encode_native(PoseSample("cf0", 7, 10**12, one.position_m, one.q_wxyz, WorldFrame.Z_UP))
    per_body = _median_us(lambda: decode_native(single), args.repeats)
    for n in (1, 10, 100):
        data = encode_frame(_frame(n, rng))

        def split(data: bytes = data, n: int = n) -> object:
            frame = decode_native_frame(data)
            rows = frame.index()
            return [frame.pose(rows[f"cf{i}"]) for i in range(n)]

        value = _median_us(split, args.repeats, per=n)
        _emit(f"n={n}", "decode_us_per_body", value, "us", **context)
        _emit(f"n={n}", "baseline_us_per_body_decode", per_body, "us", **context)
        _emit(f"n={n}", "ratio_frame_over_per_body", value / per_body, "", **context)

    alignment = MocapAlignment(12.0, np.array([0.5, -0.25, 0.0]))
    _emit("one pose", "to_ned_us", _median_us(lambda: to_ned(one.position_m, one.q_wxyz, 1, alignment),
          args.repeats), "us", **context)  # fmt: skip

    fast = _median_us(lambda: yaw_from_quaternion(one.q_wxyz), args.repeats)
    generic = _median_us(lambda: euler_from_rotation(rotation_from_quaternion(one.q_wxyz))[2], args.repeats)
    _emit("one pose", "yaw_us", fast, "us", **context)
    _emit("one pose", "baseline_us_generic_yaw", generic, "us", **context)
    _emit("one pose", "ratio_yaw_over_generic", fast / generic, "", **context)

    row = decode_native_frame(encode_frame(_frame(1, rng))).pose(0)
    ingest = PoseIngest(IngestSettings(stale_after_s=1e9, future_tolerance_s=1e9), alignment)
    clock = iter(range(10**9))

    def take() -> object:  # each row one period later, so the gate takes every one
        k = next(clock)
        moved = type(row)(row.seq, row.capture_time_ns + k * 5_000_000, row.position_m, row.q_wxyz,
                          row.frame_id, True, False, 255)  # fmt: skip
        return ingest.receive_wire(moved, 1000.0 + k * 0.005)

    _emit("one pose", "ingest_us", _median_us(take, args.repeats), "us", **context)

    variants = {
        "default": EstimatorSettings(),
        "raw_attitude": EstimatorSettings(attitude_time_constant_s=0.0),
        "constant_velocity": EstimatorSettings(predict_on_commands=False),
    }
    for n in (1, 100):
        us = {name: _median_us(_estimator_update(n, settings), args.repeats) for name, settings in variants.items()}
        _emit(f"n={n}", "estimator_us", us["default"], "us", **context)
        for name in ("raw_attitude", "constant_velocity"):
            _emit(f"n={n}", f"baseline_us_estimator_{name}", us[name], "us", **context)
            _emit(f"n={n}", f"ratio_estimator_over_{name}", us["default"] / us[name], "", **context)
    return 0


def _estimator_update(n: int, settings: EstimatorSettings) -> Callable[[], object]:
    """One update of n hovering bodies, each a pose 5 ms after the last, commanded rates and
    expected accelerations held."""
    estimator = FleetEstimator(settings, n)
    rows, position, q = np.arange(n), np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    for row in rows:
        estimator.set_rates(int(row), np.array([0.1, -0.2, 0.05]), 0.0)
        estimator.set_acceleration(int(row), np.array([0.01, -0.02, 0.0]), 0.0)
    clock = iter(range(1, 10**9))

    def update() -> object:
        t = next(clock) * 0.005
        return estimator.update(rows, np.full(n, t), position, q, t)

    return update


if __name__ == "__main__":
    sys.exit(main())
