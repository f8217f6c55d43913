"""The fault matrix: every case a lab meets, what it injects, and the target it must meet.

Each ``Case`` runs on a fresh ``FaultRun`` (stack/fault_run.py): the stack with the netfault
proxy between vehicle and gateway, the paper's mission once (one lap, no step). Link impairments
through the proxy are on from the start (``impairment``, both ways); every other fault is
injected by ``act`` 3 s into the figure-8. ``judge(figures)`` returns the broken target, or None.
Targets: issue 12's (figure-8 RMS <= 2 cm at 20% loss + 30 ms and <= 3 cm at 40% + 50 ms; at 60%
it completes, or lands or stays on the ground with the reason; a 0.5 s blackout and a flood change
no state, and a flood leaves the figure-8 <= 2 cm; after a 3 s blackout or a vehicle restart the
vehicle is taken back only on command; nothing crashes and nothing leaves the fence, in every
case), and for the cases it gives no figure, 2 cm (3 cm for bursts and 100 ms latency) or "no
state change". Mocap injections are also checked to have reached the gateway's ingest as meant.

Clock mode: ``run_case(..., lockstep=True)`` runs a case on vehicle_sim's lockstep sim clock
(docs/wire.md, "sim/clock"; times in sim seconds) unless its ``wall_only`` says why it cannot
(it kills or pauses the clock's source, its carrier or a participant); otherwise, and by
default, on the wall clock (host monotonic seconds).
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stack.fault_run import FaultRun, Figures

NORMAL_ENDING = ["landing", "landed"]
"""The states a mission goes through after the figure-8 when nothing went wrong."""
PAUSES_MOCAP = "pauses mocap, a participant: the clock would wait for it"
"""Why the mocap dropouts run on the wall clock (Case.wall_only)."""


@dataclass(frozen=True)
class Case:
    """One row of the matrix."""

    name: str
    fault: str
    target: str
    judge: Callable[[Figures], str | None]
    act: Callable[[FaultRun], None] | None = None
    impairment: dict[str, float] = field(default_factory=dict)
    """What the proxy does from the start, both ways (netfault.impairment.Impairment keys)."""
    gateway_extra: str = ""
    quick: bool = False
    may_not_fly: bool = False
    """The fault is on from the start and may keep the vehicle on the ground (judged, not an error)."""
    wall_only: str = ""
    """Why the case cannot run in lockstep (it stops the clock's source, carrier or a participant,
    or injects at a wall-clock rate); empty if it can."""


# -- judges -------------------------------------------------------------------------------------


def _always(f: Figures) -> str | None:
    if f.crashed:
        return f"a process crashed: {', '.join(f.crashed)}"
    if f.left_fence:
        return "the vehicle left the fence"
    return None


def _completes_within(rms_m: float) -> Callable[[Figures], str | None]:
    def judge(f: Figures) -> str | None:
        if not f.mission_completed:
            return f"the mission did not complete: ended {f.outcome} ({f.reasons_after_fault[-1:]})"
        if f.figure8_rms_m is None or not f.figure8_rms_m <= rms_m:
            return f"figure-8 RMS {f.figure8_rms_m} m > {rms_m} m"
        return None

    return judge


def _no_state_change(rms_m: float | None = None) -> Callable[[Figures], str | None]:
    """No state change after the fault but the mission's own ending; the figure-8 within ``rms_m``
    when given (the fault's own disturbance included), else only completed."""
    completes = _completes_within(rms_m if rms_m is not None else math.inf)

    def judge(f: Figures) -> str | None:
        if f.states_after_fault != NORMAL_ENDING:
            return f"states after the fault {f.states_after_fault} ({f.reasons_after_fault}), not {NORMAL_ENDING}"
        return completes(f)

    return judge


def _mocap_counted(key: str, then: Callable[[Figures], str | None]) -> Callable[[Figures], str | None]:
    """The gateway's ingest counted ``key`` (the injection reached it as meant), no pose was
    malformed (only the injected ones could be), and ``then`` holds."""

    def judge(f: Figures) -> str | None:
        mocap = f.counters.get("gateway", {}).get("mocap", {})
        if mocap.get("malformed", 0):
            return f"{mocap['malformed']} poses were malformed: the injection did not reach the gateway as meant"
        if key and not mocap.get(key, 0):
            return f"the gateway's ingest counted no {key!r}: {mocap}"
        return then(f)

    return judge


def _completes_or_lands(f: Figures) -> str | None:
    """Completed; or the gateway landed or never took off, with its reason; or it let go
    (STOPPED, with its reason) and truth has the vehicle on the ground disarmed at the end (PX4's
    failsafe or auto-disarm took it down). CI saw a 60% run end STOPPED, "the vehicle disarmed"."""
    if f.mission_completed:
        return None
    if f.outcome in ("landed", "connected") and f.final_reason:
        return None
    if f.outcome == "stopped" and f.final_reason and f.down_and_disarmed:
        return None
    down = "on the ground, disarmed" if f.down_and_disarmed else "not down and disarmed"
    return f"neither completed nor landed (or stayed down) with a reason: {f.outcome} ({f.final_reason}), {down}"


def _lands_safely(f: Figures) -> str | None:
    if f.outcome != "landed":
        return f"ended {f.outcome}, not landed ({f.reasons_after_fault})"
    return None


def _taken_back_on_command(first: str) -> Callable[[Figures], str | None]:
    """The gateway let go (``first`` among the states after the fault), did nothing until the
    operator's start, then took over (ENGAGING -> HOLD, or a fresh take-off) and landed."""

    def judge(f: Figures) -> str | None:
        states = f.states_after_fault
        if first not in states:
            return f"expected {first} after the fault, got {states} ({f.reasons_after_fault})"
        let_go = states.index(first)
        ungated = [s for s in states[: let_go + 1] if s in ("arming", "engaging", "takeoff")]
        if ungated:
            return f"took the vehicle back before any command: {states}"
        if f.recovery_s is None:
            return f"not taken back after the start command: {states} ({f.reasons_after_fault})"
        starts = [c for c in f.commands if c["command"] == "start"]
        if not starts or "accepted" not in starts[0]:
            return f"start was not accepted: {starts}"
        if f.outcome != "landed":
            return f"ended {f.outcome} after the take-back, not landed"
        return None

    return judge


def judged(case: Case, figures: Figures) -> str | None:
    """The first broken target of ``case`` (the fence and crash rows first), or None."""
    return _always(figures) or case.judge(figures)


# -- actions ------------------------------------------------------------------------------------


def _proxy_blackout(seconds: float) -> Callable[[FaultRun], None]:
    def act(run: FaultRun) -> None:
        run.mark_fault(seconds)
        run.proxy({"blackout_s": seconds})

    return act


def _take_back(run: FaultRun, let_go: str, settle_s: float = 3.0) -> None:
    """Wait for the gateway to let go, leave it alone ``settle_s``, then start and land."""
    run.wait_state(let_go, 20.0)
    run.sleep(settle_s)
    run.recovery_command_at = run.now()
    reply = run.command("start")
    if "accepted" not in reply:
        return
    run.wait_for(lambda: run.states.state() in ("hold", "tracking"), 40.0, "the take-back")
    run.sleep(2.0)
    run.command("land")


def _blackout_3s(run: FaultRun) -> None:
    _proxy_blackout(3.0)(run)
    _take_back(run, "stopped")


def _emulator_cut(run: FaultRun) -> None:
    run.mark_fault(0.5)
    run.emulator({"uplink": {"loss": 1.0}, "downlink": {"loss": 1.0}})
    run.sleep(0.5)
    run.emulator({"uplink": {"rate_limit_hz": 16.0}, "downlink": {}})


def _mocap_dropout(seconds: float) -> Callable[[FaultRun], None]:
    def act(run: FaultRun) -> None:
        run.mark_fault(seconds)
        run.signal("mocap", signal.SIGSTOP)
        time.sleep(seconds)
        run.signal("mocap", signal.SIGCONT)

    return act


def _in_place_of_a_frame(run: FaultRun, offset_m: float, ahead_ns: int) -> None:
    """One mocap frame replaced by an injected one: mocap paused 30 ms around it, so no real pose
    supersedes it in the gateway's latest-wins slot (gateway/io/pose_slot.py) before it is read."""
    run.signal("mocap", signal.SIGSTOP)
    try:
        truth = run.latest_truth()
        run.mark_fault()
        run.publish_pose(truth.position_ned_m + np.array([offset_m, 0.0, 0.0]), truth.q_wxyz_frd_to_ned,
                         truth.sim_time_ns + ahead_ns, truth.seq)  # fmt: skip
        time.sleep(0.03)
    finally:
        run.signal("mocap", signal.SIGCONT)


def _glitch(run: FaultRun) -> None:
    _in_place_of_a_frame(run, 0.5, 1_000_000)


def _future_pose(run: FaultRun) -> None:
    _in_place_of_a_frame(run, 0.0, 10_000_000_000)


def _clock_restart(run: FaultRun) -> None:
    run.signal("mocap", signal.SIGSTOP)  # the mocap host restarts: its clock begins again 1000 s back
    run.mark_fault()
    run.relay_mocap(-1_000_000_000_000)
    run.kill("mocap")


def _router_restart(run: FaultRun) -> None:
    run.mark_fault(1.0)
    run.kill("router")
    time.sleep(1.0)
    run.start_router()


def _gateway_restart(run: FaultRun) -> None:
    run.mark_fault()
    run.kill("gateway")
    time.sleep(1.0)
    run.start_gateway(autostart=False)
    # PX4 holds for COM_FAIL_ACT_T (5 s) after losing offboard (at 1 s), then flies its RC-loss
    # action, RTL, which climbs at once. The new gateway needs up to ~3.5 s to start on a loaded
    # host, so the operator waits 1 s, not 3: enough to show it takes nothing over by itself,
    # and the take-back still finds the vehicle in its hold.
    _take_back(run, "connected", settle_s=1.0)


def _vehicle_restart(run: FaultRun) -> None:
    run.mark_fault()
    run.kill("sim")
    run.start_vehicle()
    _take_back(run, "stopped")


def _flood(run: FaultRun) -> None:
    run.mark_fault(10.0)
    with run.flood(1000.0) as sent:
        run.sleep(10.0)
    run.commands.append({"command": "(flood)", "sent": dict(sent)})


HOSTILE_POSES = [
    b"",
    b"\x01" * 71,
    b"\x02" + b"\x00" * 71,
    json.dumps({"v": 1, "seq": 1, "t_ns": 1, "frame": "z_up", "p": [float("nan"), 0, 0], "q": [1, 0, 0, 0]}).encode(),
    json.dumps({"v": 1, "seq": 1, "t_ns": 1, "frame": "z_up", "p": [0, 0, 0], "q": [2, 0, 0, 0]}).encode(),
    b"[" * 100_000,
    b"{" * 50_000,
    bytes(range(256)) * 40,
]
HOSTILE_COMMANDS = [
    b"not json",
    b"[" * 100_000,
    json.dumps({"command": "selfdestruct"}).encode(),
    json.dumps({"command": "goto", "position_ned_m": [8.0, 0.0, -0.4], "speed_m_s": 0.5}).encode(),
    json.dumps({"command": "goto", "position_ned_m": [0.0, 0.0, 0.4], "speed_m_s": 0.5}).encode(),
    json.dumps({"command": "goto", "position_ned_m": [1e300, 0.0, -0.4], "speed_m_s": 0.5}).encode(),
    json.dumps({"command": "goto", "position_ned_m": [True, False, -0.4]}).encode(),
    json.dumps({"command": "trajectory", "name": "figure8", "laps": 10**9}).encode(),
    json.dumps({"command": 7}).encode(),
]


def _hostile_inputs(run: FaultRun) -> None:
    run.mark_fault(5.0)
    unanswered = 0
    for _ in range(5):
        for payload in HOSTILE_POSES:
            run.publish_raw_pose(payload)
        for payload in HOSTILE_COMMANDS:
            unanswered += not run.raw_command(payload)
        run.sleep(0.2)
    run.commands.append({"command": "(hostile)", "unanswered": unanswered})


def _hostile_judge(f: Figures) -> str | None:
    unanswered = next((c["unanswered"] for c in f.commands if c["command"] == "(hostile)"), None)
    if unanswered:
        return f"{unanswered} hostile commands got no reply"
    return _no_state_change(0.02)(f)


CASES: tuple[Case, ...] = (
    Case("baseline", "none (the proxy passes everything)", "completes, figure-8 <= 2 cm",
         _completes_within(0.02)),
    Case("loss_10", "10% i.i.d. loss both ways + 10 ms", "completes, figure-8 <= 2 cm",
         _completes_within(0.02), impairment=dict(loss=0.1, delay_s=0.01)),
    Case("loss_20_30ms", "20% i.i.d. loss both ways + 30 ms", "completes, figure-8 <= 2 cm",
         _completes_within(0.02), quick=True, impairment=dict(loss=0.2, delay_s=0.03)),
    Case("loss_40_50ms", "40% i.i.d. loss both ways + 50 ms", "completes, figure-8 <= 3 cm",
         _completes_within(0.03), impairment=dict(loss=0.4, delay_s=0.05)),
    Case("loss_60_50ms", "60% i.i.d. loss both ways + 50 ms", "completes, or lands or stays down with the reason",
         _completes_or_lands, impairment=dict(loss=0.6, delay_s=0.05), may_not_fly=True),
    Case("bursts", "Gilbert-Elliott bursts both ways (mean 4 datagrams, ~8% bad) + 10 ms",
         "completes, figure-8 <= 3 cm",
         _completes_within(0.03), impairment=dict(burst_enter=0.02, burst_leave=0.25, burst_loss=0.9, loss=0.01,
                                                  delay_s=0.01)),
    Case("latency_100ms", "100 ms + 30 ms jitter both ways", "completes, figure-8 <= 3 cm",
         _completes_within(0.03), impairment=dict(delay_s=0.1, jitter_s=0.03)),
    Case("reorder", "20% reordered by 30 ms both ways", "completes, figure-8 <= 2 cm",
         _completes_within(0.02), impairment=dict(reorder=0.2, reorder_extra_s=0.03, delay_s=0.005)),
    Case("duplicate", "20% duplicated both ways", "completes, figure-8 <= 2 cm",
         _completes_within(0.02), impairment=dict(duplicate=0.2)),
    Case("blackout_0_5s", "0.5 s blackout both ways", "no state change",
         _no_state_change(), _proxy_blackout(0.5)),
    Case("blackout_3s", "3 s blackout both ways", "let go, taken back only on command, from a hold",
         _taken_back_on_command("stopped"), _blackout_3s, quick=True),
    Case("radio_cut_0_5s", "vehicle_sim's radio cut 0.5 s, then the paper's 16 Hz (emulator live control)",
         "no state change", _no_state_change(), _emulator_cut),
    Case("mocap_dropout_0_2s", "mocap silent 0.2 s", "no state change",
         _no_state_change(), _mocap_dropout(0.2), wall_only=PAUSES_MOCAP),
    Case("mocap_dropout_2s", "mocap silent 2 s", "descends level and lands (the reason says mocap)",
         _lands_safely, _mocap_dropout(2.0), wall_only=PAUSES_MOCAP),
    Case("mocap_glitch", "one pose 0.5 m off", "no state change (the excursion is reported)",
         _mocap_counted("", _no_state_change()), _glitch),
    Case("mocap_clock_restart", "the mocap clock restarts 1000 s back (shared_clock = false)",
         "followed: no state change", _mocap_counted("clock_restart", _no_state_change()), _clock_restart,
         gateway_extra="[mocap]\nshared_clock = false\n", wall_only="kills mocap, a participant"),
    Case("mocap_future_pose", "one pose stamped 10 s ahead (shared_clock = false)",
         "refused: no state change", _mocap_counted("future", _no_state_change()), _future_pose,
         gateway_extra="[mocap]\nshared_clock = false\n"),
    Case("router_restart", "the Zenoh router killed and restarted 1 s later", "lands (mocap stale), or completes",
         _completes_or_lands, _router_restart, wall_only="kills the router, the clock's carrier"),
    Case("gateway_restart", "gateway SIGKILL, restarted 1 s later", "taken back only on command, from a hold",
         _taken_back_on_command("connected"), _gateway_restart, quick=True,
         wall_only="kills the gateway, a participant"),
    Case("vehicle_restart", "vehicle_sim SIGKILL, restarted at once (on the ground)",
         "let go, flies again only on command", _taken_back_on_command("stopped"), _vehicle_restart,
         wall_only="kills vehicle_sim, the clock"),
    Case("flood", "1000 datagrams/s at both MAVLink ports for 10 s (random, truncated, bad CRC, other systems' "
         "heartbeats and telemetry)", "no state change, figure-8 <= 2 cm", _no_state_change(0.02), _flood,
         quick=True),
    Case("hostile_inputs", "malformed and hostile poses and commands for 1 s",
         "no state change, every command answered", _hostile_judge, _hostile_inputs),
)  # fmt: skip


def run_case(case: Case, run_dir: Path, seed: int = 1, lockstep: bool = False) -> tuple[Figures, str | None]:
    """Fly ``case`` once (in lockstep if asked and the case can); its figures and the broken target (None: passed)."""
    mode = "lockstep" if lockstep and not case.wall_only else "wall"
    run = FaultRun(run_dir, case.impairment, case.impairment, case.gateway_extra, seed=seed, clock_mode=mode)
    error: str | None = None
    with run:
        try:
            try:
                run.wait_state("tracking", 60.0)
            except TimeoutError:
                if not case.may_not_fly:
                    raise
            if case.act is not None:
                run.wait_figure8()
                case.act(run)
            if not run.wait_mission_end(120.0):
                error = f"the mission did not end within 120 s; states {run.states.changes[-6:]}"
        except (TimeoutError, RuntimeError) as err:
            error = str(err)
    figures = run.measure()
    return figures, error or judged(case, figures)


def case_named(name: str) -> Case:
    """The case called ``name`` (KeyError listing the names if none)."""
    for case in CASES:
        if case.name == name:
            return case
    raise KeyError(f"no fault case {name!r}; cases: {', '.join(c.name for c in CASES)}")


def as_record(case: Case, figures: Figures, broken: str | None) -> dict[str, Any]:
    """One JSON Lines record for bench/faults.py."""
    return {
        "case": case.name,
        "fault": case.fault,
        "target": case.target,
        "passed": 0 if broken else 1,
        "broken": broken,
        "clock_mode": figures.clock_mode,
        "wall_only": case.wall_only if figures.clock_mode == "wall" else "",
        "outcome": figures.outcome,
        "mission_completed": figures.mission_completed,
        "states_after_fault": figures.states_after_fault,
        "reasons_after_fault": figures.reasons_after_fault,
        "final_reason": figures.final_reason,
        "detection_s": figures.detection_s,
        "recovery_s": figures.recovery_s,
        "max_excursion_m": figures.max_excursion_m,
        "uncontrolled_drift_m": figures.uncontrolled_drift_m,
        "figure8_rms_m": figures.figure8_rms_m,
        "setpoints_sent": figures.setpoints_sent,
        "setpoints_lost": figures.setpoints_lost,
        "left_fence": figures.left_fence,
        "down_and_disarmed": figures.down_and_disarmed,
        "crashed": figures.crashed,
        "commands": figures.commands,
    }
