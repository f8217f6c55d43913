"""The runnable examples in docs/ run as written."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)


@pytest.mark.parametrize("page", ["control.md"])
def test_python_examples_run(page: str, capsys: pytest.CaptureFixture[str]) -> None:
    blocks = _python_blocks((DOCS / page).read_text())
    assert blocks, f"{page} has no python example"
    for block in blocks:
        exec(compile(block, f"{page} example", "exec"), {"__name__": "docs_example"})
    assert "rates FRD rad/s" in capsys.readouterr().out


def test_the_frame_golden_bytes_in_wire_md_are_the_golden_file_s() -> None:
    text = (DOCS / "wire.md").read_text()
    block = text[text.index("Golden bytes (`frame_v1.json`, second case)") :].split("```")[1]
    golden = json.loads((DOCS.parent / "tests" / "contract" / "golden" / "frame_v1.json").read_text())
    assert "".join(block.split()) == golden["cases"][1]["native_hex"]
