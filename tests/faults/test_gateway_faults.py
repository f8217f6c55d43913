"""Gateway faults with real processes: mocap cut mid-flight ends in a level, controlled landing;
SIGTERM lands, then exits."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from tests.support.one_vehicle_stack import Recorder, fly

pytestmark = pytest.mark.slow


def test_mocap_cut_for_two_seconds_ends_in_a_level_controlled_landing(tmp_path: Path) -> None:
    def cut(recorder: Recorder, mocap: Any, gateway: Any, _: Any) -> float:
        at = time.monotonic()
        mocap.send_signal(signal.SIGSTOP)  # the mocap system goes silent
        time.sleep(2.0)
        mocap.send_signal(signal.SIGCONT)
        assert recorder.wait_for("landed", 15.0), (tmp_path / "gateway.log").read_text()
        return at

    recorder, cut_at = fly(tmp_path, cut)
    states = [s for t, s in recorder.states if t > cut_at]
    assert states[:2] == ["descending", "landed"], recorder.reasons
    descent = [tilt for t, tilt, _ in recorder.tilts if t > cut_at]
    assert descent and max(descent) < 0.3, f"tilted {max(descent):.2f} rad: not level"
    assert recorder.tilts[-1][2]  # the simulator reports it landed


def test_sigterm_lands_then_exits(tmp_path: Path) -> None:
    def terminate(recorder: Recorder, mocap: Any, gateway: Any, _: Any) -> tuple[int, float]:
        at = time.monotonic()
        gateway.send_signal(signal.SIGTERM)
        code = gateway.wait(timeout=30)
        return code, time.monotonic() - at

    recorder, (code, took) = fly(tmp_path, terminate)
    assert code == 0 and took < 21.0
    assert [s for _, s in recorder.states][-2:] == ["landing", "landed"]
