"""A harness stopped with SIGTERM stops the processes it started (stack.launch.unwind_on_sigterm):
without it, Python's default ends the harness at once and orphans them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stack.launch import ROOT

HARNESS = """
import sys, time
from pathlib import Path
from stack.launch import started, unwind_on_sigterm
if sys.argv[1] == "unwind":
    unwind_on_sigterm()
with started(["-c", "import time; time.sleep(120)"], Path(sys.argv[2])) as child:
    print(child.pid, flush=True)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _child_after_sigterm(tmp_path: Path, mode: str) -> int:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with subprocess.Popen(
        [sys.executable, "-c", HARNESS, mode, str(tmp_path / "child.log")], stdout=subprocess.PIPE, env=env, text=True
    ) as harness:
        try:
            assert harness.stdout is not None
            child = int(harness.stdout.readline())
            harness.send_signal(signal.SIGTERM)
            harness.wait(timeout=20.0)
        finally:
            if harness.poll() is None:
                harness.kill()
                harness.wait()
    return child


@pytest.mark.parametrize("mode", ["unwind", "default"])
def test_sigterm_stops_the_children_only_when_unwound(tmp_path: Path, mode: str) -> None:
    child = _child_after_sigterm(tmp_path, mode)
    try:
        deadline = time.monotonic() + 15.0
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _alive(child) is (mode == "default")  # the default orphans it: what this guards against
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
