"""Light fuzzing (10^3 inputs each, make test): every MAVLink receive path and every pose decoder
takes seeded random and mutated inputs built on the real message sets without an exception
escaping. tests/faults/test_fuzz_heavy.py runs these same tests with 10^5 datagrams and 10^4
payloads by overriding the ``counts`` fixture."""

from __future__ import annotations

import pytest

from tests.support import fuzz


@pytest.fixture
def counts() -> tuple[int, int]:
    """(datagrams per MAVLink path, payloads per pose decoder)."""
    return 1_000, 1_000


@pytest.mark.parametrize("signed", [False, True])
def test_gateway_session(signed: bool, counts: tuple[int, int]) -> None:
    counters = fuzz.fuzz_gateway_session(counts[0], seed=11, signed=signed)
    assert counters["bad_datagrams"] > 0 and counters["other_systems"] > 0  # both kinds were met


@pytest.mark.parametrize("signed", [False, True])
def test_vehicle_sim_endpoint(signed: bool, counts: tuple[int, int]) -> None:
    counters = fuzz.fuzz_vehicle_endpoint(counts[0], seed=12, signed=signed)
    assert counters["datagrams_in"] > 0 and counters["bad_datagrams"] > 0


def test_signing_provisioner(counts: tuple[int, int]) -> None:
    assert fuzz.fuzz_provisioner(counts[0], seed=13)


def test_gateway_pose_ingest(counts: tuple[int, int]) -> None:
    outcomes = fuzz.fuzz_gateway_ingest(counts[1], seed=14)
    assert outcomes["Measurement"] > 0 and outcomes["PoseRejected"] > 0


def test_mocap_pose_decoder(counts: tuple[int, int]) -> None:
    outcomes = fuzz.fuzz_mocap_decoder(counts[1], seed=15)
    assert outcomes["decoded"] > 0 and outcomes["refused"] > 0
