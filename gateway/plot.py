"""``python -m gateway.plot RUN_DIR``: the paper's Fig. 4-style plot of a flight as PNG.

Reads the gateway's flight log in RUN_DIR (flight.jsonl and its rotated parts) and, when
present, RUN_DIR/truth.jsonl (lines of ``{"t": s, "p": [x, y, z]}``, the simulator's ground
truth); without truth it plots the gateway's own estimate. Three panels of position against
reference per NED axis and the x-y figure-8. Needs matplotlib (the `plot` extra; `make demo` installs it).
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from gateway.io.flight_log import read_flight_log
from gateway.phases import Phase


def _truth(path: Path) -> tuple[list[float], list[list[float]]] | None:
    if not path.exists():
        return None
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    rows.sort(key=lambda r: r["t"])
    return [r["t"] for r in rows], [r["p"] for r in rows]


def render(run_dir: Path, out: Path) -> str:
    """Write the PNG; returns what the 'measured' curve is (truth or estimate)."""
    import matplotlib  # noqa: PLC0415 - optional dependency, loaded only to plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    flight: list[dict[str, Any]] = read_flight_log(run_dir)
    truth = _truth(run_dir / "truth.jsonl")
    times, ref, measured, phases = [], [], [], []
    for row in flight:
        if row["reference"] is None:
            continue
        if truth is not None:
            i = bisect.bisect_left(truth[0], row["t"])
            if i >= len(truth[0]) or abs(truth[0][i] - row["t"]) > 0.05:
                continue
            value = truth[1][i]
        elif row["estimate"] is not None:
            value = row["estimate"]
        else:
            continue
        times.append(row["t"])
        ref.append(row["reference"])
        measured.append(value)
        phases.append(row["phase"])
    if not times:
        raise ValueError(f"{run_dir}: no controlled ticks to plot")
    t = np.array(times) - times[0]
    r, m = np.array(ref), np.array(measured)
    label = "true" if truth is not None else "estimate"
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for i, (ax, name) in enumerate(zip(axes.flat[:3], ("x (north, m)", "y (east, m)", "z (down, m)"), strict=True)):
        ax.plot(t, m[:, i], label=label)
        ax.plot(t, r[:, i], "--", label="reference")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(name)
        ax.legend(loc="best")
    eight = [i for i, p in enumerate(phases) if p == Phase.FIGURE8] or list(range(len(phases)))
    ax = axes.flat[3]
    ax.plot(m[eight, 1], m[eight, 0], label=label)
    ax.plot(r[eight, 1], r[eight, 0], "--", label="reference")
    ax.set_xlabel("y (east, m)")
    ax.set_ylabel("x (north, m)")
    ax.set_title("figure-8" if len(eight) < len(phases) else "x-y")
    ax.axis("equal")
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return label


def main(argv: list[str] | None = None) -> int:
    """Render RUN_DIR/fig4.png (or --out)."""
    parser = argparse.ArgumentParser(prog="python -m gateway.plot", description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    out = args.out or args.run_dir / "fig4.png"
    try:
        label = render(args.run_dir, out)
    except ImportError:
        print("gateway.plot: matplotlib is not installed (pip install matplotlib)", file=sys.stderr)
        return 2
    except (OSError, ValueError, KeyError) as err:
        print(f"gateway.plot: {err}", file=sys.stderr)
        return 1
    print(f"{out} ({label} against reference)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
