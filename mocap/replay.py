"""Replay a recorded pose log (CSV or JSONL) in real time or faster.

A log row is one pose: ``t_s`` (capture time, seconds), ``body``, ``x``, ``y``, ``z``,
``qw``, ``qx``, ``qy``, ``qz`` and optionally ``frame`` (default: the replay's frame) and
``valid``. CSV has a header line with those names; JSONL has one object per line with the
same keys. Rows keep their order in the file; the replay schedules row i at
start + (t_i - t_0) / speed and stamps it with its recorded capture time.

Sans-IO: ``ReplayCore(rows, speed).start(now)``, then ``get_timer()`` / ``poses_to_send(now)``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocap.errors import MocapConfigError
from mocap.frames import WorldFrame
from mocap.pose import PoseSample

REQUIRED = ("t_s", "body", "x", "y", "z", "qw", "qx", "qy", "qz")


@dataclass(frozen=True, slots=True, eq=False)
class LogRow:
    """One parsed log row, with its line number for error messages."""

    line: int
    sample: PoseSample


def _parse_row(raw: dict[str, object], line: int, file: str, frame: WorldFrame, seq: int) -> LogRow:
    missing = [k for k in REQUIRED if k not in raw or raw[k] in (None, "")]
    if missing:
        raise MocapConfigError(file, f"line {line}", f"missing {', '.join(missing)}")
    try:
        numbers = {k: float(str(raw[k])) for k in REQUIRED if k != "body"}
        row_frame = WorldFrame.from_label(str(raw["frame"])) if raw.get("frame") not in (None, "") else frame
    except ValueError as err:
        raise MocapConfigError(file, f"line {line}", str(err)) from None
    valid = str(raw.get("valid", "true")).strip().lower() not in ("0", "false", "no")
    sample = PoseSample(
        body=str(raw["body"]),
        seq=seq,
        capture_time_ns=round(numbers["t_s"] * 1e9),
        position_m=np.array([numbers["x"], numbers["y"], numbers["z"]]),
        q_wxyz=np.array([numbers["qw"], numbers["qx"], numbers["qy"], numbers["qz"]]),
        frame=row_frame,
        valid=valid,
    )
    return LogRow(line, sample)


def _raw_rows(path: Path) -> Iterator[tuple[int, dict[str, object]]]:
    file = str(path)
    with path.open(newline="") as f:
        if path.suffix == ".csv":
            reader = csv.DictReader(f)
            for i, row in enumerate(reader, start=2):
                yield i, dict(row)
        elif path.suffix in (".jsonl", ".ndjson"):
            for i, text in enumerate(f, start=1):
                if not text.strip():
                    continue
                try:
                    doc = json.loads(text)
                except json.JSONDecodeError as err:
                    raise MocapConfigError(file, f"line {i}", f"is not JSON: {err.msg}") from None
                if not isinstance(doc, dict):
                    raise MocapConfigError(file, f"line {i}", "must be a JSON object")
                yield i, doc
        else:
            raise MocapConfigError(file, "-", "a replay log must end in .csv or .jsonl")


def read_log(path: Path, frame: WorldFrame = WorldFrame.Z_UP) -> list[LogRow]:
    """Parse a whole log; errors name the file and the line. Per-body frame numbers are assigned in order."""
    try:
        rows = []
        seqs: dict[str, int] = {}
        for line, raw in _raw_rows(path):
            body = str(raw.get("body", ""))
            seqs[body] = seqs.get(body, -1) + 1
            rows.append(_parse_row(raw, line, str(path), frame, seqs[body]))
    except OSError as err:
        raise MocapConfigError(str(path), "-", f"cannot be read: {err.strerror}") from None
    if not rows:
        raise MocapConfigError(str(path), "-", "holds no poses")
    return rows


class ReplayCore:
    """Schedules log rows for release at their recorded spacing divided by ``speed``."""

    def __init__(self, rows: Iterable[LogRow], speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self._rows = list(rows)
        self._speed = speed
        self._next = 0
        self._start_s: float | None = None
        self._t0_ns = self._rows[0].sample.capture_time_ns if self._rows else 0

    def start(self, now: float) -> None:
        """Begin playback at ``now`` (monotonic s)."""
        self._start_s = now

    @property
    def finished(self) -> bool:
        """True once every row has been released."""
        return self._next >= len(self._rows)

    def _due_time(self, index: int) -> float:
        assert self._start_s is not None, "start() first"
        return self._start_s + (self._rows[index].sample.capture_time_ns - self._t0_ns) * 1e-9 / self._speed

    def get_timer(self) -> float | None:
        """When the next row is due, or None when finished or not started."""
        if self._start_s is None or self.finished:
            return None
        return self._due_time(self._next)

    def poses_to_send(self, now: float) -> list[PoseSample]:
        """Rows due at or before ``now``."""
        due = []
        while self._start_s is not None and not self.finished and self._due_time(self._next) <= now:
            due.append(self._rows[self._next].sample)
            self._next += 1
        return due
