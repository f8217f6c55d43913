"""Light fuzzing (10^3 inputs each, make test): every MAVLink receive path and every pose decoder
takes seeded random and mutated inputs built on the real message sets without an exception
escaping; tests/faults/test_fuzz_heavy.py runs the same with 10^5 datagrams and 10^4 payloads."""

from __future__ import annotations

import pytest

from tests.support import fuzz

DATAGRAMS = 1_000
PAYLOADS = 1_000


@pytest.mark.parametrize("signed", [False, True])
def test_gateway_session(signed: bool) -> None:
    counters = fuzz.fuzz_gateway_session(DATAGRAMS, seed=11, signed=signed)
    assert counters["bad_datagrams"] > 0 and counters["other_systems"] > 0  # both kinds were met


@pytest.mark.parametrize("signed", [False, True])
def test_vehicle_sim_endpoint(signed: bool) -> None:
    counters = fuzz.fuzz_vehicle_endpoint(DATAGRAMS, seed=12, signed=signed)
    assert counters["datagrams_in"] > 0 and counters["bad_datagrams"] > 0


def test_signing_provisioner() -> None:
    assert fuzz.fuzz_provisioner(DATAGRAMS, seed=13)


def test_gateway_pose_ingest() -> None:
    outcomes = fuzz.fuzz_gateway_ingest(PAYLOADS, seed=14)
    assert outcomes["Measurement"] > 0 and outcomes["PoseRejected"] > 0


def test_mocap_pose_decoder() -> None:
    outcomes = fuzz.fuzz_mocap_decoder(PAYLOADS, seed=15)
    assert outcomes["decoded"] > 0 and outcomes["refused"] > 0
