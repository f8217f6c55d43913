"""Heavy fuzzing (make faults): 10^5 datagrams into each MAVLink receive path and 10^4 payloads
into each pose decoder, seeded, built on the real message sets; no exception may escape."""

from __future__ import annotations

import pytest

from tests.support import fuzz

DATAGRAMS = 100_000
PAYLOADS = 10_000
pytestmark = pytest.mark.timeout(900)


@pytest.mark.parametrize("signed", [False, True])
def test_gateway_session(signed: bool) -> None:
    counters = fuzz.fuzz_gateway_session(DATAGRAMS, seed=21, signed=signed)
    assert counters["bad_datagrams"] > 0 and counters["other_systems"] > 0


@pytest.mark.parametrize("signed", [False, True])
def test_vehicle_sim_endpoint(signed: bool) -> None:
    counters = fuzz.fuzz_vehicle_endpoint(DATAGRAMS, seed=22, signed=signed)
    assert counters["datagrams_in"] > 0


def test_signing_provisioner() -> None:
    assert fuzz.fuzz_provisioner(DATAGRAMS, seed=23)


def test_gateway_pose_ingest() -> None:
    outcomes = fuzz.fuzz_gateway_ingest(PAYLOADS, seed=24)
    assert outcomes["Measurement"] > 0 and outcomes["PoseRejected"] > 0


def test_mocap_pose_decoder() -> None:
    outcomes = fuzz.fuzz_mocap_decoder(PAYLOADS, seed=25)
    assert outcomes["decoded"] > 0 and outcomes["refused"] > 0
