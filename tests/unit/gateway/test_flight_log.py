"""The flight log streams, flushes, rotates into gzipped parts and reads back whole, in order."""

from __future__ import annotations

from pathlib import Path

from gateway.io.flight_log import FlightLog, read_flight_log


def test_rows_survive_rotation_and_read_back_in_order(tmp_path: Path) -> None:
    log = FlightLog(tmp_path, rotate_bytes=2_000)
    for i in range(300):
        log.write({"t": i / 16, "state": "tracking", "i": i}, now=i / 16)
    log.close()
    parts = sorted(p.name for p in tmp_path.glob("flight.*.jsonl.gz"))
    assert len(parts) >= 5 and not list(tmp_path.glob("flight.*.jsonl"))  # every full part compressed
    assert [row["i"] for row in read_flight_log(tmp_path)] == list(range(300))


def test_a_second_run_continues_the_numbering_and_a_torn_last_line_is_skipped(tmp_path: Path) -> None:
    first = FlightLog(tmp_path, rotate_bytes=200)
    for i in range(20):
        first.write({"i": i}, now=0.0)
    first.close()
    second = FlightLog(tmp_path, rotate_bytes=200)
    for i in range(20, 40):
        second.write({"i": i}, now=0.0)
    second.close()
    with (tmp_path / "flight.jsonl").open("a") as f:
        f.write('{"i": 40, "tor')  # the kill came mid-write
    assert [row["i"] for row in read_flight_log(tmp_path)] == list(range(40))


def test_rows_are_on_disk_within_a_second_without_close(tmp_path: Path) -> None:
    log = FlightLog(tmp_path)
    log.write({"i": 0}, now=0.0)  # the first write flushes
    log.write({"i": 1}, now=0.5)
    assert (tmp_path / "flight.jsonl").read_text().count("\n") == 1
    log.write({"i": 2}, now=1.2)
    assert (tmp_path / "flight.jsonl").read_text().count("\n") == 3
    log.close()
