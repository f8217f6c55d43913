"""The fault tier (``make faults``): real processes on loopback, a fault injected mid-flight.
Marked ``system`` and ``faults``; ``make test`` leaves this directory out."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark this directory's tests ``system`` and ``faults``."""
    for item in items:
        if "tests/faults/" in item.nodeid:
            item.add_marker(pytest.mark.system)
            item.add_marker(pytest.mark.faults)
