"""Run the network-fault matrix (stack/fault_cases.py) on real processes and print JSON Lines.

One record per case and figure: {"case", "fault", "target", "passed" 0/1, "broken" (the target
missed, or null), "clock_mode", "outcome", "detection_s", "recovery_s", "max_excursion_m",
"uncontrolled_drift_m", "figure8_rms_m", "setpoints_sent", "setpoints_lost", "left_fence", ...}
and a last {"summary": ...} with the pass count and the wall time. Each case flies the paper's
mission once (about a minute); the whole matrix took about 20 minutes on this 2-core host,
``--quick`` (a link loss, a long blackout, a gateway restart, a flood) about 4. With
``--lockstep`` every case that can runs on vehicle_sim's lockstep sim clock (docs/wire.md), the
rest (they stop the clock's source, carrier or a participant) on the wall clock; each record's
``clock_mode`` says which.
bench/render_reliability.py turns the output into docs/reliability.md (make bench).

Run: python bench/faults.py [--quick] [--lockstep] [--case NAME ...] [--runs DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from stack.fault_cases import CASES, as_record, case_named, run_case
from stack.launch import unwind_on_sigterm


def main(argv: list[str] | None = None) -> int:
    """Run the cases asked for; exit 0 even if some fail (the records say which)."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the representative subset (< 5 min)")
    parser.add_argument("--case", action="append", default=[], help="run only these cases (repeatable)")
    parser.add_argument("--lockstep", action="store_true", help="run every case that can in lockstep sim-clock mode")
    parser.add_argument("--runs", type=Path, default=None, help="keep each case's logs under DIR/<case>")
    args = parser.parse_args(argv)
    cases = [case_named(n) for n in args.case] if args.case else [c for c in CASES if c.quick or not args.quick]
    root = args.runs or Path(tempfile.mkdtemp(prefix="mhg-faults-"))
    started = time.monotonic()
    passed = 0
    for case in cases:
        figures, broken = run_case(case, root / case.name, lockstep=args.lockstep)
        record = as_record(case, figures, broken)
        passed += record["passed"]
        print(json.dumps(record), flush=True)
    summary = {"cases": len(cases), "passed": passed, "wall_s": round(time.monotonic() - started, 1),
               "quick": args.quick, "lockstep": args.lockstep, "runs": str(root)}  # fmt: skip
    print(json.dumps({"summary": summary}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
