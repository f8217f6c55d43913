"""The flight log on disk: tick records streamed as JSON Lines, flushed, rotated, read back whole.

``FlightLog`` appends each record to ``<dir>/flight.jsonl`` as it is produced and flushes at
least once a second, so a SIGKILLed or OOM-killed gateway leaves every row up to its last second.
Past ``rotate_bytes`` the file is renamed and gzipped to ``flight.<N>.jsonl.gz`` (N = 1, 2, ...,
oldest first) in a worker thread, off the event loop, and a new flight.jsonl begins, so memory
and the open file stay bounded for any uptime. ``read_flight_log`` reads the rotated set in order
and then flight.jsonl; a torn last line (the kill came mid-write) is skipped.

Rows are encoded by orjson (a fraction of the json module's cost: at a fleet's 16 rows per
vehicle-second the json-encoded log was a tenth of the gateway's CPU in a py-spy profile).
orjson writes a non-finite float as ``null``, so a row never fails to log for one.
"""

from __future__ import annotations

import gzip
import re
import shutil
import threading
from pathlib import Path
from typing import IO, Any

import orjson

DEFAULT_ROTATE_BYTES = 64 * 1024 * 1024
FLUSH_PERIOD_S = 1.0
_OPTIONS = orjson.OPT_APPEND_NEWLINE | orjson.OPT_SERIALIZE_NUMPY
"""numpy scalars and C-contiguous arrays are written as numbers and lists (orjson refuses them otherwise)."""
_ROTATED = re.compile(r"^flight\.(\d+)\.jsonl\.gz$")


class FlightLog:
    """One vehicle's log directory (see the module docstring)."""

    def __init__(self, directory: Path, rotate_bytes: int = DEFAULT_ROTATE_BYTES) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.directory, self.rotate_bytes = directory, rotate_bytes
        self._index = max((_rotated_index(p) for p in directory.glob("flight.*.jsonl.gz")), default=0)
        self._file: IO[bytes] = (directory / "flight.jsonl").open("ab")
        self._written = self._file.tell()
        self._last_flush_s = -float("inf")
        self._workers: list[threading.Thread] = []

    def write(self, row: dict[str, Any], now: float) -> None:
        """Append one row; flush if a second has passed; rotate past the size limit."""
        line = orjson.dumps(row, option=_OPTIONS)
        self._file.write(line)
        self._written += len(line)
        if self._written >= self.rotate_bytes:
            self._rotate()
        elif now - self._last_flush_s >= FLUSH_PERIOD_S:
            self.flush(now)

    def flush(self, now: float) -> None:
        """Hand what was written to the OS (a killed process loses nothing flushed)."""
        self._file.flush()
        self._last_flush_s = now

    def _rotate(self) -> None:
        self._file.close()
        self._index += 1
        full = self.directory / f"flight.{self._index}.jsonl"
        (self.directory / "flight.jsonl").rename(full)
        worker = threading.Thread(target=_compress, args=(full,), name=f"gzip {full.name}")
        worker.start()
        self._workers = [w for w in self._workers if w.is_alive()] + [worker]
        self._file = (self.directory / "flight.jsonl").open("ab")
        self._written = 0

    def close(self) -> None:
        """Flush, close, and wait for any compression still running."""
        self._file.close()
        for worker in self._workers:
            worker.join()


def _rotated_index(path: Path) -> int:
    match = _ROTATED.match(path.name)
    return int(match.group(1)) if match else 0


def _compress(path: Path) -> None:
    with path.open("rb") as raw, gzip.open(path.with_name(path.name + ".gz"), "wb") as packed:
        shutil.copyfileobj(raw, packed)
    path.unlink()


def read_flight_log(directory: Path) -> list[dict[str, Any]]:
    """Every row of a (possibly rotated) flight log, oldest first; a torn last line is skipped."""
    parts = sorted(directory.glob("flight.*.jsonl.gz"), key=_rotated_index)
    texts = [gzip.decompress(p.read_bytes()).decode() for p in parts if _rotated_index(p)]
    current = directory / "flight.jsonl"
    if current.exists():
        texts.append(current.read_text())
    rows = []
    for text in texts:
        lines = text.splitlines()
        for i, line in enumerate(lines):
            try:
                rows.append(orjson.loads(line))
            except orjson.JSONDecodeError:
                if i != len(lines) - 1:
                    raise
    return rows
