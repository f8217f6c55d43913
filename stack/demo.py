"""``python -m stack.demo`` (``make demo``): the local stack as separate processes, one mission, a report.

Starts a Zenoh router, vehicle_sim (configs/sim/demo.toml: the paper's 16 Hz radio with 10% loss
and 20 ms latency), the simulated mocap source and the gateway, which flies take-off, hover,
step, the figure-8 twice, hover and landing. Meanwhile it records the simulator's ground truth.
Then it prints a table per phase (RMS and max position error against the truth), link and mocap
statistics and pose-to-setpoint latency, writes runs/<timestamp>/ (flight log, truth, summary.json,
the Fig. 4-style plot of ``python -m gateway.plot``) and runs/latest, stops every process by PID,
and exits 0 only if the mission completed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from stack.launch import ROOT, TruthRecorder, errors_by_phase, free_tcp_port, free_udp_ports, started, zenoh_client

SIM_CONFIG = ROOT / "configs" / "sim" / "demo.toml"
GATEWAY_CONFIG = ROOT / "configs" / "gateway" / "demo.toml"
MOCAP_CONFIG = ROOT / "configs" / "mocap" / "sim.toml"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def _query(session: zenoh.Session, key: str) -> dict[str, Any]:
    for reply in session.get(key, timeout=3.0):
        if reply.ok is not None:
            result: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
            return result
    return {}


def _phase_table(flight: list[dict[str, Any]], truth: TruthRecorder) -> dict[str, dict[str, float]]:
    return {
        phase: {"rms_m": float(np.sqrt(np.mean(np.square(e)))), "max_m": float(np.max(e)), "samples": len(e)}
        for phase, e in errors_by_phase(flight, truth).items()
    }


def _with(text: str, config: Path, key: str, value: str) -> str:
    """``text`` with the one line ``key = ...`` set to ``value`` (ValueError unless exactly one)."""
    pattern = re.compile(rf"^{re.escape(key)}\s*=\s*[^#\n]*?(\s*#.*)?$", re.MULTILINE)
    new, count = pattern.subn(lambda m: f"{key} = {value}{m.group(1) or ''}", text)
    if count != 1:
        raise ValueError(f"{config}: expected one '{key} = ...' line to rewrite, found {count}")
    return new


def free_port_configs(run_dir: Path) -> tuple[Path, Path, Path, str]:
    """The demo's three configs copied into run_dir on free ports (router, MAVLink; no GCS link),
    so the stack runs beside another one; returns (sim, gateway, mocap, router endpoint)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    connect = f'["{endpoint}"]'
    gateway_port, sim_port = free_udp_ports(2)
    sim = SIM_CONFIG.read_text()
    for key, value in (
        ("offboard_port", str(sim_port)),
        ("offboard_remote_port", str(gateway_port)),
        ("gcs_link", "false"),
        ("connect", connect),
    ):
        sim = _with(sim, SIM_CONFIG, key, value)
    gateway = _with(
        _with(GATEWAY_CONFIG.read_text(), GATEWAY_CONFIG, "local_port", str(gateway_port)),
        GATEWAY_CONFIG,
        "connect",
        connect,
    )
    mocap = _with(MOCAP_CONFIG.read_text(), MOCAP_CONFIG, "connect", connect)
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = run_dir / "vehicle_sim.toml", run_dir / "gateway.toml", run_dir / "mocap.toml"
    for path, text in zip(paths, (sim, gateway, mocap), strict=True):
        path.write_text(text)
    return *paths, endpoint


def fly_mission(
    run_dir: Path,
    sim_config: Path = SIM_CONFIG,
    gateway_config: Path = GATEWAY_CONFIG,
    mocap_config: Path = MOCAP_CONFIG,
    timeout_s: float = 170.0,
    endpoint: str = DEFAULT_ENDPOINT,
) -> dict[str, Any]:
    """Start router, vehicle_sim, mocap and the gateway; wait for the gateway to exit (it flies
    its autostarted mission), stop everything by PID; return the summary written to run_dir."""
    run_dir.mkdir(parents=True, exist_ok=True)
    truth = TruthRecorder()
    summary: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        stack.enter_context(started(["-m", "stack.router", "--listen", endpoint], run_dir / "router.log"))
        session = stack.enter_context(zenoh_client(endpoint, wait_s=10.0))
        session.declare_subscriber("sim/vehicle1/truth", truth.on_sample)
        mocap_stats: dict[str, Any] = {}
        session.declare_subscriber(
            "stats/mocap", lambda sample: mocap_stats.update(json.loads(sample.payload.to_bytes()))
        )
        stack.enter_context(started(["-m", "vehicle_sim", "--config", str(sim_config)], run_dir / "vehicle_sim.log"))
        stack.enter_context(started(["-m", "mocap", "--config", str(mocap_config)], run_dir / "mocap.log"))
        gateway = stack.enter_context(
            started(
                ["-m", "gateway", "--config", str(gateway_config), "--log-dir", str(run_dir)],
                run_dir / "gateway.log",
                stop_timeout_s=15.0,
            )
        )
        try:
            code = gateway.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            print(f"demo: the mission did not finish within {timeout_s:.0f} s")
            code = -1
        link = _query(session, "sim/vehicle1/link")
        flight_path = run_dir / "flight.jsonl"
        flight = [json.loads(line) for line in flight_path.read_text().splitlines()] if flight_path.exists() else []
        report = json.loads((run_dir / "gateway.json").read_text()) if (run_dir / "gateway.json").exists() else {}
        transitions = report.get("transitions", [])
        completed = (
            code == 0
            and bool(transitions)
            and transitions[-1][2] == "landed"
            and any(r["phase"] == "touchdown" for r in flight)
        )
        latency_ms = np.array(report.get("latency_s", [0.0])) * 1e3
        uplink = link.get("uplink", {}).get("counters", {})
        summary = {
            "mission_completed": completed,
            "phases": _phase_table(flight, truth),
            "setpoints_sent": int(report.get("counters", {}).get("link", {}).get("setpoints_sent", 0)),
            "setpoints_delivered": int(uplink.get("delivered", 0)),
            "uplink": uplink,
            "mocap_ingest": report.get("counters", {}).get("mocap", {}),
            "mocap_publisher": dict(mocap_stats),
            "latency_ms": {"p50": float(np.percentile(latency_ms, 50)), "p99": float(np.percentile(latency_ms, 99))},
            "transitions": transitions,
        }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    truth.dump(run_dir / "truth.jsonl")
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the stack once; exit 0 only if the mission completed."""
    parser = argparse.ArgumentParser(prog="python -m stack.demo", description=__doc__)
    parser.add_argument("--runs", type=Path, default=Path("runs"))
    parser.add_argument("--timeout", type=float, default=170.0, help="seconds before the mission counts as failed")
    parser.add_argument(
        "--free-ports",
        action="store_true",
        help="run on free ports (router, MAVLink; no GCS link) instead of PX4 SITL's and Zenoh's defaults",
    )
    args = parser.parse_args(argv)
    run_dir = args.runs / time.strftime("%Y%m%d-%H%M%S")
    print("demo: Zenoh router, vehicle_sim (paper-16hz radio, 10% loss, 20 ms), mocap (sim), gateway")
    if args.free_ports:
        sim, gateway, mocap, endpoint = free_port_configs(run_dir)
        summary = fly_mission(run_dir, sim, gateway, mocap, args.timeout, endpoint)
    else:
        summary = fly_mission(run_dir, timeout_s=args.timeout)
    completed = bool(summary.get("mission_completed"))
    plot = subprocess.run(
        [sys.executable, "-m", "gateway.plot", str(run_dir)], cwd=ROOT, capture_output=True, text=True, check=False
    )
    plotted = plot.returncode == 0
    latest = args.runs / "latest"
    if latest.is_symlink() or latest.exists():
        latest.unlink()
    latest.symlink_to(run_dir.name)
    print(f"\n{'phase':<12}{'rms (mm)':>10}{'max (mm)':>10}{'samples':>9}")
    for phase, row in summary.get("phases", {}).items():
        print(f"{phase:<12}{row['rms_m'] * 1e3:>10.1f}{row['max_m'] * 1e3:>10.1f}{row['samples']:>9}")
    if summary:
        up, lat = summary["uplink"], summary["latency_ms"]
        print(
            f"\nsetpoints sent {summary['setpoints_sent']}, delivered {summary['setpoints_delivered']} "
            f"(radio: {up.get('dropped_rate', 0)} over 16 Hz, {up.get('dropped_loss', 0)} lost); "
            f"pose-to-setpoint latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms"
        )
        print(f"plot: {run_dir / 'fig4.png'}" if plotted else f"plot: skipped ({plot.stderr.strip()})")
    print(f"mission {'completed' if completed else 'FAILED'}; everything in {run_dir}")
    return 0 if completed else 1


if __name__ == "__main__":
    sys.exit(main())
