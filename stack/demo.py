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
import shutil
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import zenoh

from gateway.config import CONFIG_DIR, load_gateway_config, zenoh_settings
from gateway.io.flight_log import read_flight_log
from gateway.latency import LatencyHistogram
from mhg_common.zenoh_access import ZenohAccess
from mocap.wire import TRUTH_KEY
from stack.certs import make_certs
from stack.launch import (
    ROOT,
    TruthRecorder,
    errors_by_phase,
    free_tcp_port,
    free_udp_ports,
    started,
    unwind_on_sigterm,
    zenoh_client,
)
from vehicle_sim.config import load_config as load_sim_config

SIM_CONFIG = CONFIG_DIR / "sim" / "demo.toml"
ARDUPILOT_SIM_CONFIG = CONFIG_DIR / "sim" / "demo-ardupilot.toml"
GATEWAY_CONFIG = CONFIG_DIR / "gateway" / "demo.toml"
MOCAP_CONFIG = CONFIG_DIR / "mocap" / "sim.toml"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
SECURE_DIR = CONFIG_DIR / "secure"


def _query(session: zenoh.Session, key: str) -> dict[str, Any]:
    for reply in session.get(key, timeout=3.0):
        if reply.ok is not None:
            result: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
            return result
    return {}


class Progress:
    """What the demo prints while it flies: a line at each state or phase change, and one every 5 s
    (phase, position error against the simulator's truth, setpoints sent)."""

    PERIOD_S = 5.0

    def __init__(self, truth: TruthRecorder, out: TextIO) -> None:
        self.truth = truth
        self.out = out
        self._latest: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._shown: tuple[str, str] = ("", "")
        self._next_s = 0.0

    def on_status(self, sample: zenoh.Sample) -> None:
        """Keep the newest status (Zenoh calls this from its own threads)."""
        status = json.loads(sample.payload.to_bytes())
        with self._lock:
            self._latest = status

    def report(self, now: float) -> None:
        """Print what changed, or the periodic line when it is due."""
        with self._lock:
            status = dict(self._latest)
        if not status:
            return
        tick = status.get("tick") or {}
        state, phase = str(status.get("state", "")), str(tick.get("phase", ""))
        if (state, phase) != self._shown:
            why = f" ({status['reason']})" if state != self._shown[0] and status.get("reason") else ""
            print(f"demo: {state}{' / ' + phase if phase else ''}{why}", file=self.out, flush=True)
            self._shown = (state, phase)
            self._next_s = now + self.PERIOD_S
        elif now >= self._next_s:
            self._next_s = now + self.PERIOD_S
            error = self._error_mm(tick)
            sent = (status.get("link") or {}).get("setpoints_sent", 0)
            print(f"demo:   {phase or state}: error {error}, {sent} setpoints sent", file=self.out, flush=True)

    def _error_mm(self, tick: dict[str, Any]) -> str:
        reference, t = tick.get("reference"), tick.get("t")
        true = self.truth.at(float(t)) if reference is not None and t is not None else None
        if true is None or reference is None:
            return "-"
        return f"{float(np.linalg.norm(np.array(reference) - true)) * 1e3:.0f} mm"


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


@dataclass(frozen=True)
class DemoStack:
    """The files one demo run uses: three process configs, the router's endpoint and, on the
    secure profile, the router's Zenoh config and the config whose [zenoh] table the demo's own
    observer session uses (the operator's credentials)."""

    sim: Path
    gateway: Path
    mocap: Path
    endpoint: str
    router_config: Path | None = None
    observer: Path | None = None


PLAIN = DemoStack(SIM_CONFIG, GATEWAY_CONFIG, MOCAP_CONFIG, DEFAULT_ENDPOINT)


def secure_stack(run_dir: Path) -> DemoStack:
    """configs/secure/ copied into run_dir/secure with a fresh throwaway CA, certificates,
    passwords and signing key (stack.certs) beside it: signed MAVLink, mutual TLS, auth and ACL."""
    target = run_dir / "secure"
    target.mkdir(parents=True, exist_ok=True)
    for name in ("sim.toml", "gateway.toml", "mocap.toml", "operator.toml", "router.json5"):
        shutil.copyfile(SECURE_DIR / name, target / name)
    make_certs(target / "certs")
    return DemoStack(
        target / "sim.toml",
        target / "gateway.toml",
        target / "mocap.toml",
        "tls/127.0.0.1:7447",
        target / "router.json5",
        target / "operator.toml",
    )


def on_free_ports(run_dir: Path, demo: DemoStack) -> DemoStack:
    """``demo`` with its configs rewritten onto free ports (router, MAVLink; no GCS link), so the
    stack runs beside another one. A config already in run_dir is rewritten where it lies (its
    relative certificate paths still hold); a shipped one is copied into run_dir first."""
    scheme = demo.endpoint.split("/", 1)[0]
    endpoint = f"{scheme}/127.0.0.1:{free_tcp_port()}"
    connect = f'["{endpoint}"]'
    gateway_port, sim_port = free_udp_ports(2)
    run_dir.mkdir(parents=True, exist_ok=True)

    def rewrite(source: Path, name: str, changes: tuple[tuple[str, str], ...]) -> Path:
        text = source.read_text()
        for key, value in changes:
            text = _with(text, source, key, value)
        target = source if source.is_relative_to(run_dir) else run_dir / name
        target.write_text(text)
        return target

    sim = rewrite(
        demo.sim,
        "vehicle_sim.toml",
        (("offboard_port", str(sim_port)), ("offboard_remote_port", str(gateway_port)), ("gcs_link", "false"),
         ("connect", connect)),
    )  # fmt: skip
    gateway = rewrite(demo.gateway, "gateway.toml", (("local_port", str(gateway_port)), ("connect", connect)))
    mocap = rewrite(demo.mocap, "mocap.toml", (("connect", connect),))
    observer = rewrite(demo.observer, "observer.toml", (("connect", connect),)) if demo.observer else None
    return DemoStack(sim, gateway, mocap, endpoint, demo.router_config, observer)


def as_ardupilot(run_dir: Path, demo: DemoStack) -> DemoStack:
    """``demo`` with an ArduCopter for a vehicle: configs/sim/demo-ardupilot.toml, and the
    gateway's config copied into run_dir with ``[mavlink] autopilot = "ardupilot"``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    gateway = run_dir / "gateway.toml"
    gateway.write_text(_with(demo.gateway.read_text(), demo.gateway, "autopilot", '"ardupilot"'))
    return DemoStack(ARDUPILOT_SIM_CONFIG, gateway, demo.mocap, demo.endpoint, demo.router_config, demo.observer)


def protections(demo: DemoStack) -> dict[str, bool]:
    """What this run was protected by, read back from the configs it used (for summary.json)."""
    gateway = load_gateway_config(demo.gateway)
    sim = load_sim_config(demo.sim)
    acl = False
    if demo.router_config is not None:
        acl = json.loads(zenoh.Config.from_file(str(demo.router_config)).get_json("access_control/enabled")) is True
    access = gateway.zenoh.access
    return {
        "mavlink_signing_gateway": all(v.settings.signing_key is not None for v in gateway.vehicles),
        "mavlink_signing_vehicle": sim.settings.signing_key is not None,
        "zenoh_tls": access.root_ca_certificate is not None,
        "zenoh_client_certificates": access.certificate is not None,
        "zenoh_user_password": access.user is not None,
        "zenoh_acl": acl,
    }


def _observer_access(demo: DemoStack) -> ZenohAccess | None:
    if demo.observer is None:
        return None
    table = tomllib.loads(demo.observer.read_text())["zenoh"]
    return zenoh_settings(str(demo.observer), table).access


def fly_mission(
    run_dir: Path, demo: DemoStack = PLAIN, timeout_s: float = 170.0, progress_to: TextIO | None = None
) -> dict[str, Any]:
    """Start router, vehicle_sim, mocap and the gateway; wait for the gateway to exit (it flies
    its autostarted mission), stop everything by PID; return the summary written to run_dir.
    Progress lines go to ``progress_to`` (default stdout; a bench printing JSON Lines passes stderr)."""
    out = sys.stdout if progress_to is None else progress_to
    endpoint = demo.endpoint
    run_dir.mkdir(parents=True, exist_ok=True)
    truth = TruthRecorder()
    summary: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        router = ["-m", "stack.router", "--listen", endpoint]
        if demo.router_config is not None:
            router += ["--config", str(demo.router_config)]
        stack.enter_context(started(router, run_dir / "router.log"))
        session = stack.enter_context(zenoh_client(endpoint, wait_s=10.0, access=_observer_access(demo)))
        session.declare_subscriber(TRUTH_KEY, truth.on_sample)
        mocap_stats: dict[str, Any] = {}
        session.declare_subscriber(
            "stats/mocap", lambda sample: mocap_stats.update(json.loads(sample.payload.to_bytes()))
        )
        stack.enter_context(started(["-m", "vehicle_sim", "--config", str(demo.sim)], run_dir / "vehicle_sim.log"))
        stack.enter_context(started(["-m", "mocap", "--config", str(demo.mocap)], run_dir / "mocap.log"))
        gateway = stack.enter_context(
            started(
                ["-m", "gateway", "--config", str(demo.gateway), "--log-dir", str(run_dir)],
                run_dir / "gateway.log",
                stop_timeout_s=15.0,
            )
        )
        progress = Progress(truth, out)
        session.declare_subscriber("gateway/vehicle1/status", progress.on_status)
        deadline = time.monotonic() + timeout_s
        while gateway.poll() is None and time.monotonic() < deadline:
            time.sleep(0.25)
            progress.report(time.monotonic())
        code = gateway.poll()
        if code is None:
            print(f"demo: the mission did not finish within {timeout_s:.0f} s", file=out)
            code = -1
        link = _query(session, "sim/vehicle1/link")
        flight = read_flight_log(run_dir)
        report = json.loads((run_dir / "gateway.json").read_text()) if (run_dir / "gateway.json").exists() else {}
        transitions = report.get("transitions", [])
        completed = (
            code == 0
            and bool(transitions)
            and transitions[-1][2] == "landed"
            and any(r["phase"] == "touchdown" for r in flight)
        )
        latency = LatencyHistogram.from_json(report["latency"]) if "latency" in report else LatencyHistogram()
        uplink = link.get("uplink", {}).get("counters", {})
        summary = {
            "mission_completed": completed,
            "phases": _phase_table(flight, truth),
            "setpoints_sent": int(report.get("counters", {}).get("link", {}).get("setpoints_sent", 0)),
            "setpoints_delivered": int(uplink.get("delivered", 0)),
            "uplink": uplink,
            "mocap_ingest": report.get("counters", {}).get("mocap", {}),
            "mocap_publisher": dict(mocap_stats),
            "latency_ms": {"p50": latency.percentile_s(50) * 1e3, "p99": latency.percentile_s(99) * 1e3},
            "transitions": transitions,
            "protections": protections(demo),
            "gateway_link": report.get("counters", {}).get("link", {}),
        }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    truth.dump(run_dir / "truth.jsonl")
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the stack once; exit 0 only if the mission completed."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(prog="python -m stack.demo", description=__doc__)
    parser.add_argument("--runs", type=Path, default=Path("runs"))
    parser.add_argument("--timeout", type=float, default=170.0, help="seconds before the mission counts as failed")
    parser.add_argument(
        "--free-ports",
        action="store_true",
        help="run on free ports (router, MAVLink; no GCS link) instead of PX4 SITL's and Zenoh's defaults",
    )
    parser.add_argument(
        "--secure",
        action="store_true",
        help="the secure profile (configs/secure/): signed MAVLink both ways, Zenoh mutual TLS, "
        "user/password and the router's ACL, with a throwaway CA made for this run",
    )
    parser.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="the vehicle's autopilot: PX4 (the default) or ArduCopter (GUIDED_NOGPS, thrust as thrust)",
    )
    args = parser.parse_args(argv)
    if args.secure and args.autopilot != "px4":
        parser.error("--secure flies the PX4 vehicle only (configs/secure/sim.toml)")
    run_dir = args.runs / time.strftime("%Y%m%d-%H%M%S")
    demo = secure_stack(run_dir) if args.secure else PLAIN
    if args.autopilot == "ardupilot":
        demo = as_ardupilot(run_dir, demo)
    if args.free_ports:
        demo = on_free_ports(run_dir, demo)
    profile = "secure profile: signed MAVLink, Zenoh mTLS + user/password + ACL" if args.secure else "plain profile"
    print(
        f"demo: Zenoh router, vehicle_sim ({args.autopilot}; paper-16hz radio, 10% loss, 20 ms), mocap (sim), "
        f"gateway; {profile}"
    )
    summary = fly_mission(run_dir, demo, args.timeout)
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
