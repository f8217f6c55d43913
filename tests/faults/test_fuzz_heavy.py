"""Heavy fuzzing (make faults): the light fuzz tests of tests/unit/test_fuzz_receive_paths.py with
10^5 datagrams into each MAVLink receive path and 10^4 payloads into each pose decoder."""

from __future__ import annotations

import pytest

from tests.unit.test_fuzz_receive_paths import (
    test_gateway_pose_ingest,
    test_gateway_session,
    test_mocap_pose_decoder,
    test_signing_provisioner,
    test_vehicle_sim_endpoint,
)

__all__ = [
    "test_gateway_pose_ingest",
    "test_gateway_session",
    "test_mocap_pose_decoder",
    "test_signing_provisioner",
    "test_vehicle_sim_endpoint",
]
pytestmark = pytest.mark.timeout(900)


@pytest.fixture
def counts() -> tuple[int, int]:
    """(datagrams per MAVLink path, payloads per pose decoder)."""
    return 100_000, 10_000
