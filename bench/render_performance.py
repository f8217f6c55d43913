"""Render docs/performance.md from bench JSON Lines, so the published figures are the measured ones.

Run: make bench (each bench writes runs/bench/<name>.jsonl, then this renders them all)
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

COMMANDS = {
    "control_tick": "python bench/control_tick.py",
    "core_tick": "python bench/core_tick.py",
    "sim_speed": "python bench/sim_speed.py",
    "tracking": "python bench/tracking.py",
    "error_budget": "python bench/error_budget.py",
    "latency": "python bench/latency.py",
    "scale": "python bench/scale.py",
    "pose_path": "python bench/pose_path.py",
    "fleet_figure8": "python bench/fleet_figure8.py",
    "qp_solvers": "python bench/qp_solvers.py",
    "constrained": "python bench/constrained.py",
    "failover": "python bench/failover.py",
}

NOTES = {
    "core_tick": (
        "What the fleet core costs per vehicle tick, all of it (the supervisor's decision, the estimate "
        "predicted to the moment the setpoint acts, the law, the stream and the log record), and per "
        "mocap frame for the whole fleet, in memory as the daemon runs it (bench/core_tick.py's "
        "docstring). control_tick above is the law alone, run hot; here each tick runs between the "
        "simulation's steps, so its caches are cold, as in the daemon. n=12 ticks one vehicle per "
        "phase (B = 1); n=96 eight per phase. The baseline is the same matvec as control_tick's, at "
        "the batch size."
    ),
    "tracking": (
        "The paper's figure-8 flown in memory on a virtual clock (deterministic: same seeds for both "
        "controllers), the vehicle 10% heavier than the gateway believes, default mocap noise. Each case "
        "is the median of three radio seeds (rms_m_spread: the largest minus the smallest). "
        "ratio_rms_mpc_over_cascade below 1 means the MPC tracks better. The cascade is PX4's "
        "structure and default gains run off-board at the same 16 Hz (docs/control.md); its P-PID "
        "lags a moving reference and, unlike the MPC, has no preview of it. check/* flies the paper's "
        "mission once in memory and once through real processes on loopback, as a check that the two "
        "agree; the real processes feel a shared host's load, so compare several --check-only runs "
        "before reading much into one ratio."
    ),
    "error_budget": (
        "Where the figure-8's millimetres come from: flown in memory, the first row with perfect mocap, "
        "an ideal link and the true mass, each next row adding one impairment (latency and jitter; "
        "0.2 mm position noise; 0.2 degrees attitude noise; dropouts, occlusions and outliers; a 10% "
        "mass error; the radio's 20% loss and 30 ms). share_mm is the row's RMS over the previous row's "
        "in quadrature. 'default' is the law as shipped (the disturbance observer with its thrust scale, "
        "the estimator predicting on the commanded acceleration, acceleration noise 0.1); "
        "'constant-velocity' the estimator's former constant-velocity prediction (acceleration noise "
        "0.3); 'integral' the defaults before the observer (the position integral, 2.0 per s², and that "
        "filter); 'raw-attitude' the pose's attitude unfiltered (attitude_time_constant_s = 0). "
        "The law alone on the reference plant with the true state: about 0.5 mm "
        "(tests/integration/test_closed_loop.py). With no disturbance, a 10% mass error, a 10% weaker "
        "thrust curve or a side push of a tenth of the weight (acting since before the engagement): "
        "engaged/* engages the vehicle afresh at hover from the believed hover thrust (as a take-over "
        "is when the autopilot does not say what it holds the vehicle with: ArduPilot, or PX4 in another "
        "gateway's rate OFFBOARD; the observer's prior read from the measured tilt); takeover/* takes it "
        "over from PX4's HOLD, whose position loop knows the true weight, from the thrust PX4 reports; "
        "engaged-step/* as engaged/*, the push starting at the engagement. The RMS over 3-10 s after it, "
        "the largest error over "
        "0-10 s, and the overshoot: how far past the point the vehicle went after the largest error of "
        "the first 2 s, along that error."
    ),
    "latency": (
        "Real processes on loopback, link emulation off, mocap at 200 Hz without its occlusions "
        "(stack/fleet.hovering), hovering vehicles. latency_ms_* "
        "is DESIGN.md's pose-to-setpoint latency at the receiving socket: from the capture timestamp, so "
        "it includes the simulated mocap's own 4-5 ms latency, counted from the capture instant as a real "
        "system's is (vehicle_sim's lag in publishing truth on a loaded 2-core machine adds only where it "
        "outgrows that: docs/mocap.md). in_gateway_ms_* is the gateway's own share (pose arrival to the "
        "setpoint leaving its socket, both stamped by the gateway); at_gateway_socket_ms_p50 is the "
        "gateway's own measurement from the capture time to right after sendto (every setpoint); "
        "to_gateway_ms_* is the share before the gateway, from the capture time to the pose's arrival "
        "(the simulated mocap's own 4-5 ms, on purpose, and Zenoh's hop through the router). The "
        "others count setpoints a pose triggered only (setpoints_from_stale_pose: those "
        "the timer ran when a pose was missing: a dropped frame, a rejected outlier). Each case is "
        "flown three times; each figure is the median "
        "of its three runs (the JSON Lines list every run's value in each_run)."
    ),
    "scale": (
        "Departure from the issue's wording, on purpose: the 5 ms p99 budget is applied to the gateway's "
        "own share (in_gateway_ms_p99). The end-to-end figure (latency_ms_p99) starts at the capture "
        "timestamp and includes the simulated mocap's fixed 4-5 ms latency, so it cannot meet 5 ms "
        "whatever the gateway does; it is reported beside it. vehicle_sim and the mocap source run in "
        "other processes on the same 2 cores, so they compete with the gateway; the sweep doubles N "
        "while every vehicle's ticks send their setpoints at >= 15.9 Hz (min_rate_hz, the minimum over "
        "vehicles, half-period repeats not counted) and "
        "stops at the first N whose rates fail, that does not take off, or past --max (100, after 64); "
        "max_vehicles is the largest N that passed both budgets. The hovers' mocap has no occlusions: its "
        "0.05/s bursts of 0.1 s mean hide one body of 100 for over the supervisor's 0.5 s about once in a "
        "30 s flight, and that vehicle lands by design (stack/fleet.hovering). Latencies are of setpoints a "
        "pose triggered: those the timer ran when a pose was missing (a dropped frame, a rejected outlier) "
        "fly an older pose and are counted in setpoints_from_stale_pose instead. "
        "baseline_ms_python_loop is the host's speed just before each N (10^6 pure-Python additions): this shared "
        "host swings by 2x within minutes, so compare two runs' rows through it. Since 2026-12-23 a fleet's ticks are "
        "spread over up to 12 phases and keep them (docs/gateway.md); before, a stall at the daemon's start could pull "
        "every vehicle into one phase. Each N is flown three times: each figure is the median of its three runs, and "
        "the pass and the stop are decided on the medians (*_spread: the largest run minus the smallest; the JSON "
        "Lines list every run's value in each_run)."
    ),
    "fleet_figure8": (
        "One gateway process flies a grid of hummingbirds 2 m apart through the real processes on "
        "loopback (mocap 200 Hz, 16 Hz control, link emulation off), each with its own fence (the cell "
        "around its slot) flying the paper's figure-8 above its slot at its own phase (starts spread "
        "over one period). Error is |truth - reference| at each tick of the figure-8; one row per "
        "vehicle, then the fleet. The grid is the issue's 10 x 10 (the default); the bench flies it once, "
        "so the figures below are one run: README gives the three runs of the day it was regenerated. "
        "The vehicles that start last fly their figure-8 while the whole fleet is airborne, on a fuller "
        "host: they make the histogram's second hump.\n\n"
        "![The fleet's true paths and the per-vehicle RMS](fleet_figure8.png)"
    ),
    "qp_solvers": (
        "The constrained MPC's QP (gateway/control/constraints.py: N = 12, 33 moves, the limits on "
        "the thrust floor and ceiling, a 25 degree tilt and the tilt rate, as many as the context's "
        "limits) at each tick of a closed loop "
        "on the prediction model: a 2 m step from hover, then a 6x figure-8, the limits active in most "
        "ticks. Matrices set up once, warm-started where the API allows. DAQP (cold) is the reference "
        "the others are measured against; daqp-warm is its workspace starting from the last active set, "
        "what the gateway flies; the closed form's matvec is the baseline. The goal: median <= 0.5 ms, "
        "p99 <= 2 ms."
    ),
    "constrained": (
        'controller = "mpc-constrained" beside the closed form ("mpc") in memory (vehicle_sim\'s '
        "physics, rate loop and motors; the lab mocap; an ideal link; the true mass), the tuning's 45 degree "
        "tilt limit: step_2m is the fastest goto a command takes (2 m in 1 s, minimum jerk: about 50 degrees "
        "of tilt asked), figure8_6x the paper's figure-8 at 6x (inside every limit: the two laws fly it "
        "alike), figure8_8x at 8x, where the closed form's asks pass the thrust ceiling and the tilt rate "
        "and Σ's clamps cut them (clamped_ticks). There the constrained law, planning within the limits, "
        "keeps the vehicle near the path where the closed form swings wide. On the step it keeps the tilt "
        "limit and so trails a reference that asks for more (its max error the larger, by design) and "
        "settles sooner. qp_* count the flight's ticks by outcome (take-off included); tick_us are the 8x "
        "figure-8's ticks replayed three times through a fresh law of each kind (each tick's least time), "
        "qp_us their difference (the QP stage)."
    ),
    "failover": (
        "Three meshed Zenoh routers, vehicle_sim behind MAVProxy, mocap at 200 Hz and two gateways "
        "holding a hovering vehicle (docs/scale-out.md): the owner SIGKILLed N times, each time "
        "restarted to stand by. takeover_s is from the kill to the new owner's first setpoint at the "
        "vehicle (vehicle_sim's record of handovers), setpoint_gap_s the silence between the two owners' "
        "setpoints, excursion_m the vehicle's largest distance from where it was over 3 s."
    ),
}


def render(records: list[dict[str, object]]) -> str:
    """One table per bench: a row per case, a column per metric."""
    by_bench: dict[str, dict[str, dict[str, str]]] = defaultdict(lambda: defaultdict(dict))
    context: dict[str, dict[str, object]] = {}
    for r in records:
        bench, case, metric = str(r["bench"]), str(r["case"]), str(r["metric"])
        by_bench[bench][case][metric] = f"{r['value']} {r['unit']}"
        extra = {k: v for k, v in r.items() if k not in {"bench", "case", "metric", "value", "unit"}}
        # Context is what every record of the bench shares (per-record notes stay out).
        context[bench] = (
            extra if bench not in context else {k: v for k, v in context[bench].items() if extra.get(k) == v}
        )
    lines = [
        "# Performance",
        "",
        "Generated by `bench/render_performance.py` from the JSON Lines the benchmarks print; do not edit",
        "by hand. Machine-speed figures come with a baseline measured in the same run.",
    ]
    for bench, cases in by_bench.items():
        metrics = sorted({m for row in cases.values() for m in row})
        lines += ["", f"## {bench}", "", f"Command: `{COMMANDS.get(bench, 'python bench/' + bench + '.py')}`", ""]
        if bench in NOTES:
            lines += [NOTES[bench], ""]
        lines.append("Context: " + ", ".join(f"{k}={v}" for k, v in sorted(context[bench].items())))
        lines += ["", "| case | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
        for case, row in cases.items():
            lines.append(f"| {case} | " + " | ".join(row.get(m, "") for m in metrics) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Read the files named on the command line and print the page."""
    records = [json.loads(line) for path in argv for line in Path(path).read_text().splitlines() if line.strip()]
    sys.stdout.write(render(records))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
