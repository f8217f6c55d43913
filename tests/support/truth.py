"""Truth samples for mocap tests: the sim/truth layout of docs/wire.md, written out here
independently of mocap.wire so that the decoder is checked against the document, not itself."""

from __future__ import annotations

import math
import struct

import numpy as np

from mocap.wire import TruthSample
from tests.support.plant import Array

TRUTH_HEADER = struct.Struct("<BBHIq")  # version, reserved, count, seq, sim_time_ns
TRUTH_RECORD = struct.Struct("<20sB3x" + "d" * 18)  # name, flags, reserved, the state


def circle_truth(seq: int, t_s: float, radius_m: float = 1.0, omega_rad_s: float = 0.5) -> TruthSample:
    """A vehicle flying a level circle 1 m up, nose along the velocity."""
    angle = omega_rad_s * t_s
    position = np.array([radius_m * math.cos(angle), radius_m * math.sin(angle), -1.0])
    velocity = radius_m * omega_rad_s * np.array([-math.sin(angle), math.cos(angle), 0.0])
    yaw = angle + math.pi / 2
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return TruthSample(
        seq,
        round(t_s * 1e9),
        position,
        velocity,
        q,
        np.array([0.0, 0.0, omega_rad_s]),
        14.7,
        np.full(4, 800.0),
        True,
        False,
    )


def encode_truth(samples: dict[str, TruthSample]) -> bytes:
    """One sim/truth frame of these vehicles (all at the first one's time and seq), packed from
    the layout in docs/wire.md."""
    first = next(iter(samples.values()))
    records = []
    for name, sample in samples.items():
        flags = (1 if sample.armed else 0) | (2 if sample.landed else 0)
        values: Array = np.concatenate(
            (
                sample.position_ned_m,
                sample.velocity_ned_m_s,
                sample.q_wxyz_frd_to_ned,
                sample.rates_frd_rad_s,
                [sample.thrust_n],
                sample.motor_speeds_rad_s,
            )
        )
        records.append(TRUTH_RECORD.pack(name.encode(), flags, *values.tolist()))
    return TRUTH_HEADER.pack(1, 0, len(samples), first.seq, first.sim_time_ns) + b"".join(records)
