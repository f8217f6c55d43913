"""Benchmark a fleet's tracking through the real processes: every vehicle flies the paper's figure-8.

One gateway process flies ``--rows`` x ``--columns`` hummingbirds standing 2 m apart on vehicle_sim's
grid (stack/fleet.py: router, vehicle_sim, mocap at 200 Hz and the gateway as processes on
loopback, link emulation off). Each vehicle has its own fence, the 2 m cell around its slot, and
flies the paper's mission without the step (take-off, hover, one figure-8 above its slot, land);
the start commands are spread over one figure-8 period, so each flies it at its own phase. Error
is |truth - reference| at each control tick of the figure-8 phase, truth from vehicle_sim's
sim/truth.

Prints JSON Lines (DESIGN.md section 7):
  rms_m              case vehicle<i>, each vehicle's RMS over its figure-8
  rms_m_median, rms_m_max, max_m                         case fleet
  completed          case fleet: vehicles that flew the figure-8 and landed, of all (exit 1 and
                     the run's logs kept, named on stderr, unless every one did)
Writes the plot (``--plot``, default docs/fleet_figure8.png): the fleet's true paths from above
and a histogram of the per-vehicle RMS.
Run: python bench/fleet_figure8.py [--rows R] [--columns C] [--plot PATH]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no screen: files only
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator

from gateway.control.trajectory import FigureEight
from stack.bench_output import emitter
from stack.fleet import FleetStack, fleet_stack, gateway_logs
from stack.launch import errors_by_phase, unwind_on_sigterm

_emit = emitter("fleet_figure8", digits=6)
SPACING_M = 2.0
MISSION = "[mission]\nlaps = 1\nstep_test = false\n\n"


def _fly(fleet: FleetStack, timeout_s: float) -> dict[str, str]:
    """Start the vehicles spread over one figure-8 period and wait up to ``timeout_s`` for all to
    land; each vehicle's state at the end (``"landed"`` for those that did)."""
    names = fleet.names
    if not fleet.wait_for_state(names, {"connected"}, 30.0 + len(names)):
        raise RuntimeError(f"not all {len(names)} vehicles connected (see {fleet.run_dir})")
    period = FigureEight().period_s
    for i, name in enumerate(names):
        time.sleep(period / len(names) if i else 0.0)
        reply = fleet.start(name)
        if "accepted" not in reply:
            raise RuntimeError(f"{name}: start not accepted: {reply}")
    fleet.wait_for_state(names, {"landed"}, timeout_s)
    return {name: str(fleet.status(name).get("state")) for name in names}


def _plot(path: Path, paths: dict[str, np.ndarray], rms_mm: list[float], title: str, columns: int) -> None:
    fig, (top, hist) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.3, 1]})
    half = 0.5 * SPACING_M
    for xyz in paths.values():
        top.plot(xyz[:, 1], xyz[:, 0], lw=0.7)  # east right, north up
    for i in range(len(paths)):  # each vehicle's fence: the cell around its slot
        north, east = SPACING_M * (i // columns), SPACING_M * (i % columns)
        top.add_patch(Rectangle((east - half, north - half), SPACING_M, SPACING_M, fill=False, ls=":", lw=0.5))
    top.set_aspect("equal")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_title("true paths during the figure-8")
    hist.hist(rms_mm, bins=max(5, len(rms_mm) // 2), color="tab:blue", edgecolor="white")
    hist.set_xlabel("RMS error against truth (mm)")
    hist.set_ylabel("vehicles")
    hist.yaxis.set_major_locator(MaxNLocator(integer=True))
    hist.set_title("per-vehicle RMS over its figure-8")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Fly the fleet once and print its records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--rows", type=int, default=10, help="grid rows (default 10: the issue's 10 x 10)")
    parser.add_argument("--columns", type=int, default=10)
    parser.add_argument("--plot", type=Path, default=Path("docs/fleet_figure8.png"))
    args = parser.parse_args(argv)
    count = args.rows * args.columns
    context: dict[str, Any] = {
        "vehicles": count,
        "grid": f"{args.rows}x{args.columns}",
        "spacing_m": SPACING_M,
        "mocap_hz": 200.0,
        "rate_hz": 16.0,
        "cpus": os.cpu_count(),
    }
    run = Path(tempfile.mkdtemp(prefix="fleet_figure8-"))
    with fleet_stack(run, count, spacing_m=SPACING_M, columns=args.columns, slot_fences=True, mission=MISSION) as fleet:
        states = _fly(fleet, 120.0 + 2.0 * count)
        truth = fleet.truth
    logs = gateway_logs(run, fleet.names)
    rms: dict[str, float] = {}
    worst = 0.0
    paths: dict[str, np.ndarray] = {}
    for name in fleet.names:
        rows, _ = logs[name]
        errors = errors_by_phase(rows, truth[name]).get("figure8", [])
        if not errors:
            continue
        rms[name] = math.sqrt(float(np.mean(np.square(errors))))
        worst = max(worst, float(np.max(errors)))
        ticks = [r["t"] for r in rows if r["phase"] == "figure8"]
        samples = [truth[name].at(t) for t in ticks]
        paths[name] = np.array([s for s in samples if s is not None])
        _emit(name, "rms_m", rms[name], "m", **context)
    values = list(rms.values())
    completed = [name for name in rms if states[name] == "landed"]
    _emit("fleet", "completed", float(len(completed)), "vehicles", of=count, **context)
    if values:
        _emit("fleet", "rms_m_median", float(np.median(values)), "m", **context)
        _emit("fleet", "rms_m_max", float(np.max(values)), "m", **context)
        _emit("fleet", "max_m", worst, "m", **context)
        title = f"{count} vehicles, {args.rows} x {args.columns} at {SPACING_M:g} m, one gateway process"
        _plot(args.plot, paths, [v * 1e3 for v in values], title, args.columns)
    if len(completed) == count:
        shutil.rmtree(run)
        return 0
    missing = {name: state for name, state in states.items() if name not in completed}
    flown = sum(name in rms for name in missing)
    print(
        f"fleet_figure8: {len(missing)} of {count} did not fly the figure-8 and land ({flown} of them flew"
        f" some of it); their states at the end: {missing}; the run's logs are kept in {run}",
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":
    sys.exit(main())
