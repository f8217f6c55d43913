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
import bisect
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
TRUTH = struct.Struct("<BBHIq3d3d4d3dd4d")  # docs/wire.md: sim/<vehicle>/truth


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)


def _session(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    for _ in range(50):
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            time.sleep(0.2)
    raise RuntimeError(f"no Zenoh router at {endpoint}")


class _Truth:
    """Ground truth positions by sim time (the host's monotonic clock in real-time mode)."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.positions: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        if len(data) != TRUTH.size:
            return
        values = TRUTH.unpack(data)
        with self._lock:
            self.times.append(values[4] * 1e-9)
            self.positions.append((values[5], values[6], values[7]))

    def dump(self, path: Path) -> None:
        """Write the truth as JSON Lines {"t": s, "p": [x, y, z]} (what gateway.plot reads)."""
        with self._lock, path.open("w") as f:
            for t, p in zip(self.times, self.positions, strict=True):
                f.write(json.dumps({"t": t, "p": list(p)}) + "\n")

    def at(self, t: float) -> np.ndarray | None:
        with self._lock:
            i = bisect.bisect_left(self.times, t)
            if not self.times or i >= len(self.times) or abs(self.times[i] - t) > 0.05:
                return None
            return np.array(self.positions[i])


def _query(session: zenoh.Session, key: str) -> dict[str, Any]:
    for reply in session.get(key, timeout=3.0):
        if reply.ok is not None:
            result: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
            return result
    return {}


def _phase_table(flight: list[dict[str, Any]], truth: _Truth) -> dict[str, dict[str, float]]:
    errors: dict[str, list[float]] = {}
    for row in flight:
        if row["reference"] is None:
            continue
        true = truth.at(row["t"])
        if true is not None:
            errors.setdefault(row["phase"], []).append(float(np.linalg.norm(true - np.array(row["reference"]))))
    return {
        phase: {"rms_m": float(np.sqrt(np.mean(np.square(e)))), "max_m": float(np.max(e)), "samples": len(e)}
        for phase, e in errors.items()
    }


def main(argv: list[str] | None = None) -> int:
    """Run the stack once; exit 0 only if the mission completed."""
    parser = argparse.ArgumentParser(prog="python -m stack.demo", description=__doc__)
    parser.add_argument("--runs", type=Path, default=Path("runs"))
    parser.add_argument("--timeout", type=float, default=170.0, help="seconds before the mission counts as failed")
    args = parser.parse_args(argv)
    run_dir = args.runs / time.strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    endpoint = "tcp/127.0.0.1:7447"
    print("demo: Zenoh router, vehicle_sim (paper-16hz radio, 10% loss, 20 ms), mocap (sim), gateway")
    processes = [_start(["-m", "stack.router", "--listen", endpoint], run_dir / "router.log")]
    truth = _Truth()
    session = None
    completed = False
    summary: dict[str, Any] = {}
    try:
        session = _session(endpoint)
        session.declare_subscriber("sim/vehicle1/truth", truth.on_sample)
        mocap_stats: dict[str, Any] = {}
        session.declare_subscriber(
            "stats/mocap", lambda sample: mocap_stats.update(json.loads(sample.payload.to_bytes()))
        )
        processes.append(
            _start(["-m", "vehicle_sim", "--config", "configs/sim/demo.toml"], run_dir / "vehicle_sim.log")
        )
        processes.append(_start(["-m", "mocap", "--config", "configs/mocap/sim.toml"], run_dir / "mocap.log"))
        gateway = _start(
            ["-m", "gateway", "--config", "configs/gateway/demo.toml", "--log-dir", str(run_dir)],
            run_dir / "gateway.log",
        )
        try:
            code = gateway.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            print(f"demo: the mission did not finish within {args.timeout:.0f} s")
            _stop(gateway)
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
        phases = _phase_table(flight, truth)
        latency_ms = np.array(report.get("latency_s", [0.0])) * 1e3
        uplink = link.get("uplink", {}).get("counters", {})
        summary = {
            "mission_completed": completed,
            "phases": phases,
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
        plot = subprocess.run(
            [sys.executable, "-m", "gateway.plot", str(run_dir)], cwd=ROOT, capture_output=True, text=True, check=False
        )
        plotted = plot.returncode == 0
    finally:
        for process in reversed(processes):
            _stop(process)
        if session is not None:
            session.close()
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
