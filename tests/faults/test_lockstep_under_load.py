"""Verdicts that do not depend on an idle machine: a subset of the fault matrix in lockstep
sim-clock mode (mhg_common/lockstep.py) with a CPU hog on every core meets the same targets as
the matrix on an idle host (tests/faults/test_fault_matrix.py). The hogs are checked to have run:
a test whose load never happened would prove nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from stack.fault_cases import as_record, case_named, run_case

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
UNDER_LOAD = ("loss_20_30ms", "blackout_0_5s")
"""A lossy, delayed link and a blackout: the cases whose verdicts a starved stack used to fake."""
HOG = "while True: pass"


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (Linux /proc), in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.fixture
def cpu_hogs() -> Iterator[list[subprocess.Popen[bytes]]]:
    """One busy-looping process per core, stopped by PID afterwards."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=10)


@pytest.mark.parametrize("name", UNDER_LOAD)
def test_lockstep_verdict_holds_with_every_core_hogged(
    name: str, cpu_hogs: list[subprocess.Popen[bytes]], tmp_path: Path
) -> None:
    started = time.monotonic()
    case = case_named(name)
    figures, broken = run_case(case, tmp_path, lockstep=True)
    wall_s = time.monotonic() - started
    record = as_record(case, figures, broken)
    assert figures.clock_mode == "lockstep"
    assert broken is None, f"{name} under load: {broken}\n{json.dumps(record, indent=1)}"
    hogged = [_cpu_seconds(h.pid) for h in cpu_hogs]
    assert all(cpu > 0.3 * wall_s for cpu in hogged), f"the hogs did not load the host: {hogged} of {wall_s:.0f} s"
