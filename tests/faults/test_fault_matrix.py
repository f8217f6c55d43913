"""The network-fault matrix (stack/fault_cases.py) on real processes, one test per case: each
case's target holds, nothing crashes, nothing leaves the fence. Every case that can runs in
lockstep sim-clock mode (a busy CI host then slows it instead of faking faults); the rest, on
the wall clock. bench/faults.py --lockstep runs the same cases for docs/reliability.md.

Verdicts that do not depend on an idle machine: the UNDER_LOAD cases run with a busy-looping
process on every core, and the hogs are checked to have run (a test whose load never happened
would prove nothing); their targets are the same as every other case's."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from stack.fault_cases import CASES, Case, as_record, run_case
from stack.fleet import cpu_seconds

pytestmark = pytest.mark.slow
UNDER_LOAD = ("loss_20_30ms", "blackout_0_5s")
"""A lossy, delayed link and a blackout: the cases whose verdicts a starved stack used to fake."""
HOG = "while True: pass"


@pytest.fixture
def cpu_hogs(request: pytest.FixtureRequest) -> Iterator[list[subprocess.Popen[bytes]]]:
    """One busy-looping process per core for the UNDER_LOAD cases (none for the others), stopped by PID."""
    case: Case = request.node.callspec.params["case"]
    count = (os.cpu_count() or 2) if case.name in UNDER_LOAD else 0
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(count)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=10)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case_meets_its_target(case: Case, tmp_path: Path, cpu_hogs: list[subprocess.Popen[bytes]]) -> None:
    started = time.monotonic()
    figures, broken = run_case(case, tmp_path, lockstep=True)
    wall_s = time.monotonic() - started
    assert figures.clock_mode == ("wall" if case.wall_only else "lockstep")
    record = as_record(case, figures, broken)
    load = f" (every core hogged for {wall_s:.0f} s)" if cpu_hogs else ""
    assert broken is None, f"{case.name}{load}: {broken}\n{json.dumps(record, indent=1)}"
    hogged = [cpu_seconds(h.pid) for h in cpu_hogs]
    assert all(cpu > 0.3 * wall_s for cpu in hogged), f"the hogs did not load the host: {hogged} of {wall_s:.0f} s"


def test_the_cases_under_load_run_in_lockstep() -> None:
    """A hog on a wall-clock case would fake the very fault the lockstep rules out."""
    named = {c.name: c for c in CASES}
    assert all(name in named and not named[name].wall_only for name in UNDER_LOAD)
