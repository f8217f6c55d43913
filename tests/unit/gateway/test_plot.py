"""gateway.plot renders a flight log (with and without truth) into a PNG."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gateway.plot import main

pytest.importorskip("matplotlib", reason="matplotlib (the plot's optional dependency) is not installed")


def _run_dir(tmp_path: Path, with_truth: bool) -> Path:
    rows = []
    for k in range(200):
        t = k * 0.0625
        p = [0.6 * (k % 7) / 7, 0.1, -0.4]
        rows.append({"t": t, "phase": "figure8" if k > 50 else "hover", "reference": p, "estimate": p})
    (tmp_path / "flight.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    if with_truth:
        (tmp_path / "truth.jsonl").write_text(
            "\n".join(json.dumps({"t": r["t"], "p": r["reference"]}) for r in rows) + "\n"
        )
    return tmp_path


@pytest.mark.parametrize("with_truth", [True, False])
def test_renders_a_png(tmp_path: Path, with_truth: bool, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run_dir(tmp_path, with_truth)
    assert main([str(run)]) == 0
    assert (run / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert ("true" if with_truth else "estimate") in capsys.readouterr().out


def test_a_missing_log_is_an_error_not_a_traceback(tmp_path: Path) -> None:
    assert main([str(tmp_path)]) == 1
