"""`make demo`'s in-process flight completes and writes the summary the README promises."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_demo_completes_and_writes_summary(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "tests.support.inprocess_demo"],
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "in-process" in result.stdout
    summary = json.loads((tmp_path / "runs" / "latest" / "summary.json").read_text())
    assert summary["mission_completed"] is True
    assert 0 < summary["setpoints_delivered"] < summary["setpoints_sent"]
    for phase in summary["phases"].values():
        assert set(phase) == {"rms_m", "max_m", "samples"} and phase["samples"] > 0
    assert summary["phases"]["figure8_lap2"]["rms_m"] < 0.005
