"""The network-fault matrix (stack/fault_cases.py) on real processes, one test per case: each
case's target holds, nothing crashes, nothing leaves the fence. Every case that can runs in
lockstep sim-clock mode (a busy CI host then slows it instead of faking faults); the rest, on
the wall clock. bench/faults.py --lockstep runs the same cases for docs/reliability.md."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stack.fault_cases import CASES, Case, as_record, run_case

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case_meets_its_target(case: Case, tmp_path: Path) -> None:
    figures, broken = run_case(case, tmp_path, lockstep=True)
    assert figures.clock_mode == ("wall" if case.wall_only else "lockstep")
    record = as_record(case, figures, broken)
    assert broken is None, f"{case.name}: {broken}\n{json.dumps(record, indent=1)}"
