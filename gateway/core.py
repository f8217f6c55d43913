"""The gateway for one vehicle as a sans-IO core: poses and datagrams in, datagrams and a log out.

Joins ingest -> estimator -> supervisor -> controller -> MAVLink session on the caller's clock.
The control tick runs at the tuning's rate; it is aligned to pose arrival (a pose arriving when a
tick is nearly due runs it at once), so the setpoint is computed from the freshest pose, and a
timer runs it anyway if poses stop. The estimate is predicted to the moment the setpoint will
act: now + link latency + half the hold interval.

The ingest, the estimator and the controller are this vehicle's rows of arrays shared with the
rest of a fleet (gateway/fleet.py), and a tick comes in two phases, ``begin_tick`` (the
supervisor's decision and the control law's inputs) and ``finish_tick`` (the setpoint out), so
the fleet runs one law update for every vehicle due between them. Alone, ``_tick`` runs the two
around this vehicle's own row. ``finish_tick`` is itself two halves, ``stream_tick`` (the setpoint
queued) and ``book_tick`` (the estimator's expectations and the log record), so a fleet queues,
and its daemon sends, every vehicle's setpoint before any vehicle's bookkeeping.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gateway.autopilots import PX4, AutopilotProfile
from gateway.commands import SafetySettings, check_path, checked_arguments
from gateway.control.controller import Controller
from gateway.control.setpoints import Estimate, Setpoint
from gateway.control.sigma import SigmaSingular
from gateway.control.trajectory import Reference
from gateway.control.tuning import Tuning
from gateway.control.vehicle import VehicleParams
from gateway.estimator import (
    MAX_MODEL_EXTRAPOLATION_S,
    EstimatorSettings,
    PoseEstimator,
)
from gateway.frames import MocapAlignment
from gateway.ingest import IngestSettings, Measurement, PoseIngest
from gateway.mavlink_session import (
    DEFAULT_UNSIGNED_ALLOWED,
    GATEWAY_COMPID,
    GATEWAY_SYSID,
    GATEWAY_TYPE,
    ArmedChanged,
    CommandAcked,
    MavlinkSession,
    ModeChanged,
    ModeConfirmed,
    VehicleRestarted,
)
from gateway.phases import LANDING_PHASES, Phase
from gateway.pose_wire import PoseRejected
from gateway.references import Hold, Mission, Quintic, goto_mission, paper_mission, trajectory_mission
from gateway.supervisor import IN_AIR, Command, Decision, Observation, Output, State, Supervisor, SupervisorSettings
from mhg_geometry.rotations import (
    FloatArray,
    euler_from_quaternion,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    yaw_from_quaternion,
    yaw_of,
)

ON_GROUND = 1
GROUND_TOLERANCE_M = 0.05
"""How far below the fence's floor (the ground, NED z = 0) a measured position may be: a vehicle
standing on the floor reads a few mm either side of it."""
FALLBACK_LATENCY_S = 0.02
"""The look-ahead's latency until the first TIMESYNC round trip is measured."""
MAX_MEASURED_LATENCY_S = 0.25
"""A measured latency is used up to this: beyond it the link is no control link."""
ENGAGE_AT_REST_M_S = 0.3
"""A take-over primes the observer from a hover (the autopilot's thrust, or the believed one) only
below this speed: the prior assumes the held thrust balances the vehicle, which a vehicle still
braking or climbing breaks."""
RECORD_BUFFER = 1024
"""Tick records kept for the consumer to take (about a minute at 16 Hz); the rest is the consumer's."""
ATTITUDE_FROM_POSE_S = 0.1
"""How old a pose's attitude may be before the vehicle's own attitude telemetry replaces it."""
YAW_OFFSET_FRESH_S = 0.05
"""The yaw offset between mocap and the vehicle's own frame is learnt only from a pose and an
attitude telemetry both at most this old, so the vehicle has not turned much between them."""
YAW_OFFSET_TIME_S = 0.5
"""The time constant of the yaw offset's low-pass: the offset is constant but for the vehicle's
heading drift, so it may be slow; a tick's sample moves it by 1 - exp(-dt / this)."""


@dataclass(frozen=True, slots=True, eq=False)
class GatewaySettings:
    """Everything one vehicle's core needs (validated by the config loader)."""

    vehicle: VehicleParams
    tuning: Tuning
    controller: str = "mpc"  # or "cascade": PX4's structure and default gains, the baseline and fallback
    target_sysid: int = 1
    ingest: IngestSettings = field(default_factory=IngestSettings)
    alignment: MocapAlignment = field(default_factory=MocapAlignment)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    supervisor: SupervisorSettings = field(default_factory=SupervisorSettings)
    link_latency_s: float | None = None
    """For the look-ahead; None: measured by TIMESYNC (``FALLBACK_LATENCY_S`` until the first)."""
    uplink_rate_hz: float = 0.0  # a radio's frame budget (the paper's 16 Hz); 0: unlimited
    safety: SafetySettings = field(default_factory=SafetySettings)
    max_position_std_m: float = 0.05
    descend_thrust_fraction: float = 0.92
    mission_altitude_m: float = 0.4
    mission_laps: int = 2
    mission_step_test: bool = True
    """The paper's 0.3 m step before the figure-8 (``[mission] step_test``)."""
    signing_key: bytes | None = None
    unsigned_allowed: frozenset[int] = DEFAULT_UNSIGNED_ALLOWED
    trim_telemetry: bool = True
    """Switch off the vehicle's streams the gateway does not read (gateway/mavlink_session.py)."""
    own_sysid: int = GATEWAY_SYSID
    """The gateway's MAVLink identity: system and component id, HEARTBEAT type."""
    own_compid: int = GATEWAY_COMPID
    own_type: int = GATEWAY_TYPE
    vision_hz: float = 30.0
    """Forward the mocap's accepted poses to the autopilot as external vision (ODOMETRY) at this
    rate of capture time (``[mavlink] vision_hz``; PX4 asks for 30-50 Hz); 0: off."""
    vision_frame: int = mav.MAV_FRAME_LOCAL_FRD
    """ODOMETRY's pose frame (gateway.mavlink_session.VISION_FRAMES)."""
    autopilot: AutopilotProfile = PX4
    """The vehicle's autopilot (gateway.autopilots): its modes, streams and required parameters."""


@dataclass(frozen=True, slots=True, eq=False)
class TickRecord:
    """One control tick, for the flight log (NED, SI)."""

    time_s: float
    state: str
    phase: str
    estimate_ned_m: FloatArray | None
    velocity_ned_m_s: FloatArray | None
    reference_ned_m: FloatArray | None
    rates_frd_rad_s: FloatArray | None
    thrust_norm: float | None
    pose_capture_s: float | None
    mocap_age_s: float
    u_n_s: FloatArray | None = None
    mocap_rejected: int = 0
    vehicle_connected: bool = False
    vehicle_mode: tuple[int, int] | None = None
    pose_arrival_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready row, every float at full precision (16 of these a vehicle-second: built
        from ``tolist``, never float by float)."""

        def vec(v: FloatArray | None) -> list[float] | None:
            return None if v is None else v.tolist()

        return {
            "t": self.time_s,
            "state": self.state,
            "phase": self.phase,
            "estimate": vec(self.estimate_ned_m),
            "velocity": vec(self.velocity_ned_m_s),
            "reference": vec(self.reference_ned_m),
            "rates": vec(self.rates_frd_rad_s),
            "thrust": self.thrust_norm,
            "pose_capture": self.pose_capture_s,
            "mocap_age": self.mocap_age_s if math.isfinite(self.mocap_age_s) else None,  # strict JSON
            "u": vec(self.u_n_s),
            "mocap_rejected": self.mocap_rejected,
            "vehicle_connected": self.vehicle_connected,
            "vehicle_mode": None if self.vehicle_mode is None else list(self.vehicle_mode),
            "pose_arrival": self.pose_arrival_s,
        }


@dataclass(frozen=True, slots=True, eq=False)
class ControlDue:
    """A tick that needs the control law: the law's inputs for this vehicle (the estimate and
    reference at mission time ``t_ref``), and what the tick finishes with."""

    decision: Decision
    now: float
    latency_s: float
    estimate: Estimate
    reference: Reference
    t_ref: float


def _fence_bounds(safety: SafetySettings) -> tuple[list[float], list[float]]:
    """The fence's corners as floats, the floor lowered by GROUND_TOLERANCE_M (a vehicle standing
    on the ground, its pose a little below z = 0, is inside)."""
    high = safety.geofence_max_ned_m + np.array([0.0, 0.0, GROUND_TOLERANCE_M])
    return [float(v) for v in safety.geofence_min_ned_m], [float(v) for v in high]


class GatewayCore:
    """One vehicle (see the module docstring)."""

    def __init__(
        self,
        settings: GatewaySettings,
        now: float,
        wall_clock_10us: Callable[[], int] | None = None,
        *,
        ingest: PoseIngest | None = None,
        estimator: PoseEstimator | None = None,
        controller: Controller | None = None,
    ) -> None:
        """``wall_clock_10us`` stamps signed frames (MAVLink's 10 us since 2015); needed with a key.
        ``ingest``, ``estimator`` and ``controller`` are this vehicle's rows of a fleet's
        (gateway/fleet.py), which a mocap frame and a fleet tick update for many vehicles at once;
        by default the core has its own."""
        self.settings = settings
        self._fence = _fence_bounds(settings.safety)
        self.controller = (
            controller if controller is not None else Controller(settings.vehicle, settings.tuning, settings.controller)
        )
        self.ingest = ingest if ingest is not None else PoseIngest(settings.ingest, settings.alignment)
        self.estimator = estimator if estimator is not None else PoseEstimator(settings.estimator)
        self.session = MavlinkSession(
            settings.target_sysid,
            now,
            own_sysid=settings.own_sysid,
            own_compid=settings.own_compid,
            own_type=settings.own_type,
            signing_key=settings.signing_key,
            wall_clock_10us=wall_clock_10us,
            unsigned_allowed=settings.unsigned_allowed,
            uplink_rate_hz=settings.uplink_rate_hz,
            trim_telemetry=settings.trim_telemetry,
            autopilot=settings.autopilot,
        )
        self.supervisor = Supervisor(settings.supervisor)
        self.counters: Counter[str] = Counter()
        self._records: deque[TickRecord] = deque(maxlen=RECORD_BUFFER)
        self.last_record: TickRecord | None = None
        self._period = settings.tuning.period_s
        self._next_tick_s = now
        self._mode_confirmed = False
        self._arm_refused = False
        self._vehicle_restarted = False
        self._repeat: tuple[float, tuple[float, float, float], float] | None = None
        self._reference: Reference | None = None
        self._mission: Mission | None = None
        self._state = State.DISCONNECTED
        self._pending: Mission | None = None
        self._ticket = 0
        self._tickets: deque[tuple[int, str]] = deque()
        self._replies: deque[tuple[int, dict[str, str]]] = deque()
        self._yaw_offset: float | None = None
        self._yaw_learnt_s = -math.inf
        self._now = now
        self.last_sent_capture_s: float | None = None
        self._last_rates = np.zeros(3)
        self._vision_period_s = 1.0 / settings.vision_hz if settings.vision_hz > 0 else math.inf
        self._vision_due_s = -math.inf
        self._vision_sent_capture_s = -math.inf
        self._offboard = settings.autopilot.offboard_mode
        self.flies = True
        """Whether this gateway owns the vehicle (gateway/ownership.py); a standby sends it no
        setpoints and no external vision, only what any ground station may (heartbeats, stream requests)."""

    # -- inputs ---------------------------------------------------------------------------------

    def receive_pose(self, data: bytes, encoding: str, now: float) -> None:
        """A pose sample arrived; a tick that is nearly due runs now, on this fresh pose."""
        self._take(self.ingest.receive(data, encoding, now), now)

    def _take(self, result: Measurement | PoseRejected, now: float) -> None:
        if isinstance(result, Measurement):
            self.estimator.update(result)
            self.forward_vision()
        if self.tick_due(now):
            self._tick(now)

    def forward_vision(self, on_schedule: bool = False) -> bool:
        """Hand the newest accepted pose to the autopilot as external vision when one is due: on
        the capture clock, every ``1 / vision_hz`` on average, so a 200 Hz mocap forwards 30 Hz
        evenly (``on_schedule``: the caller, a fleet, keeps that schedule for all its vehicles;
        the core then only checks that it has a pose it has not forwarded). Only poses the
        ingest gate and the filter took are forwarded, so the autopilot never sees an outlier the
        gateway refused, and an occlusion stops the stream (PX4's EV timeout then tells its
        estimator). True when a pose was queued: the caller sends it now."""
        if self._vision_period_s == math.inf or not self.estimator.initialised or not self.flies:
            return False
        capture = self.estimator.last_capture_s
        if capture <= self._vision_sent_capture_s:
            return False
        if not on_schedule:
            if capture < self._vision_due_s:
                return False
            period, late = self._vision_period_s, capture - self._vision_due_s
            self._vision_due_s = (self._vision_due_s if late < period else capture) + period  # no burst after a gap
        self._vision_sent_capture_s = capture
        fleet, row = self.estimator.fleet, self.estimator.row
        self.session.send_vision(fleet.measured_ned_m[row], fleet.q_wxyz[row], capture, self.settings.vision_frame)
        return True

    def receive_datagram(self, data: bytes, now: float) -> bool:
        """MAVLink from the vehicle; True if a frame of it was taken from the vehicle (signed, when
        signing is on): only then may the sender's address be taken for the vehicle's."""
        taken = self.session.receive_datagram(data, now)
        self._drain_session_events()
        return taken

    def has_output(self) -> bool:
        """Whether anything waits for the daemon: a frame to send, a command's reply, a tick record.

        A vehicle's datagram that leaves this False needs no flush and no new timer: taking it can
        only push a deadline later (the vehicle heard, a command settled), never earlier. Whatever
        would come sooner (a reply to its TIMESYNC, the next parameter request) is a queued frame."""
        return self.session.has_output() or bool(self._replies) or bool(self._records)

    def command(self, name: str, args: Mapping[str, Any] | None, now: float) -> int:
        """Queue an operator command; its reply comes from ``next_reply`` after the tick that takes it.

        arm, start (or takeoff), hold, resume, land, estop, and goto {"position_ned_m": [x, y, z],
        "speed_m_s": 0.5} or trajectory {"name": "figure8" | "circle", "laps": 1, "speed": 1.0}.
        goto and trajectory paths are built from the present estimate and checked against the fence
        now (command_safety); bad arguments and unsafe paths raise ValueError naming the rule.
        estop is taken at once, not at the next tick. Returns the command's ticket."""
        args = dict(args or {})
        asked = name  # the reply names what the operator sent (takeoff, goto), not the supervisor's word
        if name == "takeoff":
            name = Command.START
        if name in ("goto", "trajectory"):
            self._pending = self._planned(name, checked_arguments(name, args), now)
            name = Command.TRACK
        self.supervisor.command(name)
        self._ticket += 1
        self._tickets.append((self._ticket, asked))
        if name == Command.ESTOP:
            self._tick(now)
        return self._ticket

    def shut_down(self, now: float) -> bool:
        """The first SIGTERM: a vehicle in the air is landed (True: wait until it is down); one on
        the ground is stood down and disarmed if armed (False: done within a second)."""
        state = self.supervisor.state
        if state in IN_AIR:
            if state not in (State.LANDING, State.DESCENDING):
                self.command(Command.LAND, None, now)
            return True
        self.supervisor.stand_down(now, "shutdown: stood down on the ground")
        if self.session.armed:
            self.session.disarm(now)
        return False

    def set_owner(self, flies: bool, now: float, why: str, take_over: bool = False) -> None:
        """Ownership changed (gateway/ownership.py). Lost: nothing more is streamed, from this
        tick (a setpoint's pending repeat included). Won with ``take_over`` (the last owner went):
        a vehicle in the air is flown on from a hold at its present position; the command's
        verdict says whether it was (one on the ground waits for the operator)."""
        self.flies = flies
        if not flies:
            self._repeat = None
            self.session.drop_setpoints()
            if self.supervisor.relinquish(now, why):
                self.counters["ownership_lost_in_flight"] += 1
        elif take_over:
            self.command(Command.TAKE_OVER.value, None, now)

    def set_safety(self, safety: SafetySettings) -> None:
        """A new fence and command margins (SIGHUP; the caller checks that it only tightens)."""
        self.settings = replace(self.settings, safety=safety)
        self._fence = _fence_bounds(safety)

    def next_reply(self) -> tuple[int, dict[str, str]] | None:
        """(ticket, reply) for the oldest answered command: {"accepted": name, "detail": why} or
        {"refused": name, "reason": why}; None when no answer is waiting."""
        return self._replies.popleft() if self._replies else None

    def _planned(self, name: str, args: dict[str, Any], now: float) -> Mission:
        """The goto or trajectory mission from where the vehicle is now, refused if its path is unsafe."""
        estimate = self.estimator.predict(now)
        if estimate is None:
            raise ValueError(f"{name} refused: no position estimate yet")
        here = estimate.position_ned_m
        yaw = float(yaw_from_quaternion(estimate.q_wxyz_body_to_ned))
        t = self.supervisor.mission_time(now)
        if name == "goto":
            mission = goto_mission(t, here, np.array(args["position_ned_m"], dtype=float), args["speed_m_s"], yaw)
        else:
            mission = trajectory_mission(t, here, args["name"], args["laps"], args["speed"], yaw)
        check_path(mission, t, self.settings.safety)
        return mission

    # -- outputs --------------------------------------------------------------------------------

    def datagrams_to_send(self, now: float) -> list[bytes]:
        """MAVLink to the vehicle (paced to the uplink rate, if one is set)."""
        return self.session.datagrams_to_send(now)

    def get_timer(self) -> float:
        """The next tick (late by a few ms if poses stopped), a setpoint's repeat or a session deadline."""
        due = min(self.session.get_timer(), self._next_tick_s + 0.25 * self._period)
        return due if self._repeat is None else min(due, self._repeat[0])

    def handle_timer(self, now: float) -> None:
        """Run the session's timers, a setpoint's repeat and a tick that no pose triggered."""
        if now >= self.session.get_timer():
            self.session.handle_timer(now)
            self._drain_session_events()
        if self._repeat is not None and now >= self._repeat[0]:
            _, rates, thrust = self._repeat
            self._repeat = None
            self.session.send_rates(rates, thrust, now)
            self.counters["setpoints_repeated"] += 1
        if now >= self._next_tick_s + 0.25 * self._period:
            self.counters["ticks_on_timer"] += 1  # no pose ran it in time: poses stopped, or the loop is behind
            self._tick(now)

    # -- the tick -------------------------------------------------------------------------------

    def _drain_session_events(self) -> None:
        while (event := self.session.next_event()) is not None:
            if isinstance(event, ModeConfirmed) and (event.main, event.sub) == self._offboard:
                self._mode_confirmed = True
            elif isinstance(event, ModeChanged) and (event.main, event.sub) != self._offboard:
                self._mode_confirmed = False
            elif isinstance(event, CommandAcked) and event.command == 400 and event.result != 0:
                self._arm_refused = True
            elif isinstance(event, VehicleRestarted):
                self._vehicle_restarted = True
                self._mode_confirmed = False
            elif isinstance(event, ArmedChanged):
                self.counters["armed" if event.armed else "disarmed"] += 1

    def _observation(self, now: float) -> Observation:
        fleet, row = self.estimator.fleet, self.estimator.row
        seen = bool(fleet.initialised[row])
        pose_age = now - float(fleet.capture_s[row]) if seen else math.inf
        # The fence is judged on measured positions: an extrapolation through a mocap gap is not evidence.
        inside = True
        if seen:
            (x, y, z), (lo_x, lo_y, lo_z), (hi_x, hi_y, hi_z) = fleet.measured_ned_m[row].tolist(), *self._fence
            inside = lo_x <= x <= hi_x and lo_y <= y <= hi_y and lo_z <= z <= hi_z
        session = self.session
        return Observation(
            now=now,
            vehicle_connected=session.connected and session.prepared,
            vehicle_offboard=session.mode == self._offboard,
            vehicle_armed=session.armed,
            vehicle_on_ground=session.landed_state == ON_GROUND,
            mode_confirmed=self._mode_confirmed,
            arm_refused=self._arm_refused,
            mocap_age_s=pose_age,
            estimate_ok=seen and fleet.position_std_m(row) < self.settings.max_position_std_m,
            inside_geofence=inside,
            mission_phase=self._phase_at(now),
            vehicle_restarted=self._vehicle_restarted,
        )

    def _phase_at(self, now: float) -> Phase | None:
        """The mission's phase at ``now`` (None without a mission)."""
        mission = self._mission
        return None if mission is None else mission.segment_at(self.supervisor.mission_time(now)).name

    def shift_ticks(self, fraction: float) -> None:
        """Move this vehicle's ticks ``fraction`` of a period later (once, before the first; the
        phase is kept from then on): the fleet spreads its vehicles' ticks over the period
        (gateway/fleet.py, TICK_PHASES)."""
        self._next_tick_s += fraction * self._period

    def tick_due(self, now: float) -> bool:
        """Whether a pose arriving at ``now`` should run the tick (it is nearly due)."""
        return now >= self._next_tick_s - 0.25 * self._period

    def _tick(self, now: float) -> None:
        """A tick of this vehicle alone: its law's update for its one row."""
        due = self.begin_tick(now)
        if due is not None:
            self.finish_alone(due)

    def finish_alone(self, due: ControlDue) -> None:
        """Finish a controlling tick through this vehicle's own row of its law."""
        try:
            out = self.controller.update(due.estimate, due.reference, due.now, due.t_ref)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
            self._fault(due.now, err)
            return
        self.finish_tick(due, out)

    def begin_tick(self, now: float) -> ControlDue | None:
        """The tick up to the control law: the supervisor's decision, its commands and outputs.
        Returns what the law needs when the decision is to control (the caller runs the law, for
        this vehicle alone or batched with others, and hands the result to ``finish_tick``);
        None when the tick is already complete."""
        self._now = now
        self.counters["ticks"] += 1
        self._next_tick_s += self._period
        if self._next_tick_s < now + 0.5 * self._period:  # late: skip whole periods, keep the phase
            self._next_tick_s += math.ceil((now + 0.5 * self._period - self._next_tick_s) / self._period) * self._period
        self._learn_yaw_offset(now)
        try:
            decision = self.supervisor.step(self._observation(now))
            self._answer(decision)
            self._arm_refused = self._vehicle_restarted = False
            self._on_transition(decision, now)
            if any(v.command is Command.TRACK and v.accepted for v in decision.verdicts) and self._pending is not None:
                self._mission = self._reference = self._pending
                self.counters["command:track"] += 1
            if any(v.command is Command.TRACK for v in decision.verdicts):
                self._pending = None
            return self._act(decision, now)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
            self._fault(now, err)
            return None

    def finish_tick(self, due: ControlDue, out: Setpoint | SigmaSingular) -> None:
        """The rest of a controlling tick once the law gave this vehicle's setpoint: stream it
        (``stream_tick``), then its bookkeeping (``book_tick``)."""
        if self.stream_tick(due, out):
            self.book_tick(due, out)

    def stream_tick(self, due: ControlDue, out: Setpoint | SigmaSingular) -> bool:
        """The first half of ``finish_tick``: queue the law's setpoint for the vehicle. True if it
        was queued; then the caller may put it on the wire before ``book_tick``, so a fleet's
        setpoints leave before any vehicle's bookkeeping (the caller must call it before this
        vehicle's next input). False: the tick ended in a fault, and there is nothing to book."""
        try:
            if not isinstance(out, Setpoint):
                raise ValueError(f"Σ is singular: {out.reason}")
            if out.qp is not None:  # the constrained MPC: where this tick's moves came from
                self.counters[f"qp:{out.qp.name.lower()}"] += 1
            rates = out.body_rates_frd_rad_s
            self._last_rates = rates
            self._stream((float(rates[0]), float(rates[1]), float(rates[2])), out.thrust_norm, due.now)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
            self._fault(due.now, err)
            return False
        return True

    def book_tick(self, due: ControlDue, out: Setpoint | SigmaSingular) -> None:
        """The second half of ``finish_tick``, once the setpoint ``stream_tick`` queued is out:
        tell the estimator what rates and acceleration to expect, log the tick."""
        try:
            self._book(due, out)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
            self._fault(due.now, err)

    def _fault(self, now: float, err: Exception) -> None:
        self.counters["internal_faults"] += 1
        self._repeat = None
        self.supervisor.fault(now, repr(err))
        self._state = self.supervisor.state

    def _on_transition(self, decision: Decision, now: float) -> None:
        if decision.state is self._state:
            return
        previous, self._state = self._state, decision.state
        self.counters[f"state:{decision.state.value}"] += 1
        if previous is State.ARMING and decision.state in (State.CONNECTED, State.DISCONNECTED):
            # The gateway gave up arming, but its ARM_DISARM may still land (a late ACK over a lossy
            # link): take it back, so no vehicle is left armed on the ground by an attempt abandoned.
            self.session.disarm(now)
            self.counters["disarm_after_failed_arming"] += 1
        estimate = self.estimator.predict(now)
        here = estimate.position_ned_m if estimate is not None else np.zeros(3)
        yaw = float(yaw_from_quaternion(estimate.q_wxyz_body_to_ned)) if estimate is not None else 0.0
        mission_now = self.supervisor.mission_time(now)
        if decision.state is State.TAKEOFF:
            self._mission = paper_mission(
                mission_now + 0.5,
                here,
                self.settings.mission_altitude_m,
                self.settings.mission_laps,
                yaw,
                self.settings.mission_step_test,
            )
            self._reference = self._mission
            self.controller.reset(thrust_n=0.0)
        elif decision.state is State.ENGAGING:
            self._reference = Hold(here, yaw)
            self._engage(estimate)
        elif decision.state is State.HOLD:
            self._reference = Hold(here, yaw)
        elif decision.state is State.TRACKING and previous is State.HOLD and self._mission is not None:
            self._reference = self._mission
        elif decision.state is State.LANDING and not (
            self._mission and self._mission.segment_at(mission_now).name in LANDING_PHASES
        ):
            ground = np.array([here[0], here[1], 0.3])
            self._reference = Quintic.rest_to_rest(mission_now, max(2.0, -here[2] / 0.3), here, ground, yaw)

    def engage(self, now: float) -> None:
        """Start the law afresh at ``now`` on the vehicle as it flies, as entering ENGAGING does
        (``_engage``), the reference kept: the in-memory stack's fresh engagement of a vehicle
        hovering under this gateway (stack/in_memory.py, ``engaged_at_hover``)."""
        self._engage(self.estimator.predict(now))

    def _engage(self, estimate: Estimate | None) -> None:
        """Take over a flying vehicle without a thrust jump. Near rest, the disturbance observer is
        primed with the force that balances a hover at the measured attitude:
          * at the thrust its autopilot holds it with (its fresh ATTITUDE_TARGET), trusted as the
            true hover (``engaged_from_autopilot_thrust``);
          * else at the believed hover thrust (ArduPilot, which does not say; PX4 in rate OFFBOARD
            under another gateway, whose last attitude setpoint is stale): the tilt still says
            where a steady push comes from, so the first tick holds against it instead of levelling
            the vehicle into a drift, and the observer learns the rest from its first innovation
            (``engaged_from_believed_hover``).
        Moving faster than ENGAGE_AT_REST_M_S (no hover to read a balance from), from the believed
        hover thrust with the observer learning from zero (``engaged_while_moving``)."""
        thrust_norm = self.session.hover_thrust_norm()
        at_rest = estimate is not None and float(np.linalg.norm(estimate.velocity_ned_m_s)) <= ENGAGE_AT_REST_M_S
        if estimate is None or not at_rest:
            self.counters["engaged_while_moving"] += 1
            self.controller.reset()
        elif thrust_norm is None:
            self.counters["engaged_from_believed_hover"] += 1
            self.controller.reset(hovering_q_wxyz=estimate.q_wxyz_body_to_ned, thrust_known=False)
        else:
            self.counters["engaged_from_autopilot_thrust"] += 1
            thrust_n = self.settings.vehicle.thrust_curve.thrust_n(thrust_norm)
            self.controller.reset(thrust_n, estimate.q_wxyz_body_to_ned)

    def _answer(self, decision: Decision) -> None:
        for verdict in decision.verdicts:
            ticket, asked = self._tickets.popleft()
            if verdict.accepted:
                self._replies.append((ticket, {"accepted": asked, "detail": verdict.reason}))
            else:
                self.counters[f"command_refused:{asked}"] += 1
                self._replies.append((ticket, {"refused": asked, "reason": verdict.reason}))

    def _act(self, decision: Decision, now: float) -> ControlDue | None:
        self._repeat = None  # a repeat belongs to its own tick only: never after a kill, a stop, a fault
        if decision.request_offboard:
            self._mode_confirmed = False  # confirmed anew, by a heartbeat after this request
            self.session.request_mode(*self._offboard, now)
        if decision.request_arm:
            self.session.arm(now)
        if decision.request_kill:
            self.session.emergency_stop(now)
        latency = self.link_latency_s
        t_act = now + latency + 0.5 * self._period
        record: dict[str, Any] = {"rates": None, "thrust": None, "reference": None, "u": None}
        if decision.output is Output.IDLE:
            self._stream((0.0, 0.0, 0.0), 0.0, now)
            self._note_rates(now + latency, np.zeros(3))
            record.update(rates=np.zeros(3), thrust=0.0)
        elif decision.output is Output.DESCEND:
            rates, thrust = self._descend_setpoint()
            self._stream(rates, thrust, now)
            self._note_rates(now + latency, np.array(rates))
            record.update(rates=np.array(rates), thrust=thrust)
        elif decision.output is Output.CONTROL and self._reference is not None:
            estimate = self._predicted_estimate(t_act)
            return ControlDue(decision, now, latency, estimate, self._reference, self.supervisor.mission_time(t_act))
        self._record(decision, now, record)
        return None

    def _book(self, due: ControlDue, out: Setpoint | SigmaSingular) -> None:
        assert isinstance(out, Setpoint)  # stream_tick refused the rest
        now, latency = due.now, due.latency_s
        self._note_rates(now + latency, out.body_rates_frd_rad_s)
        vehicle = self.settings.vehicle
        drag = vehicle.gravity_m_s2 * self.controller.drag_cbar_s_per_m * due.estimate.velocity_ned_m_s
        self.estimator.set_acceleration(out.force_n / vehicle.mass_kg - drag, now + latency)
        reference_now = due.reference.sample(self.supervisor.mission_time(now)).position_ned_m  # logged at tick time
        record = {
            "rates": out.body_rates_frd_rad_s,
            "thrust": out.thrust_norm,
            "reference": reference_now,
            "u": out.u_n_s,
        }
        self._record(due.decision, now, record)

    def _stream(self, rates: tuple[float, float, float], thrust: float, now: float) -> None:
        """Send this tick's setpoint, and once more half a period later while the link loses
        frames (``MavlinkSession.lossy``) unless a radio's frame budget is set: an i.i.d. loss of
        p then leaves the vehicle without the tick's command with p² instead of p, and a repeat of
        the command it already flies changes nothing else. A link that loses nothing (a wire,
        loopback) gets no repeats: they would double a fleet's uplink and the vehicles' work."""
        self.session.send_rates(rates, thrust, now)
        if self.settings.uplink_rate_hz == 0.0 and self.session.lossy(now):
            self._repeat = (now + 0.5 * self._period, rates, thrust)

    def _note_rates(self, effective_s: float, rates_frd_rad_s: FloatArray) -> None:
        """The body rates the vehicle flies from ``effective_s`` (send time + link latency) on."""
        self.estimator.set_rates(rates_frd_rad_s, effective_s)

    def _predicted_estimate(self, t_act: float) -> Estimate:
        """Position and velocity from the filter and an attitude, all at t_act.

        The attitude is the newest pose's, filtered (gateway/estimator.py), turned by the rates
        commanded since, each from the moment it reached the vehicle (send time + link latency)
        until the next did: over a delayed link the vehicle still flies the setpoints in flight.
        When the pose itself is older than ATTITUDE_FROM_POSE_S (a mocap gap), turning it by the
        controller's own rates would feed them back into the estimate; the vehicle's own attitude
        telemetry takes over then, rotated by the yaw offset between the two frames learnt while
        both were fresh.
        """
        if not self.estimator.initialised:
            raise ValueError("no estimate to control from")
        t_pose = self.estimator.last_capture_s
        telemetry = self.session.q_wxyz
        telemetry_fresh = telemetry is not None and self._now - self.session.attitude_time_s < ATTITUDE_FROM_POSE_S
        if self._now - t_pose <= ATTITUDE_FROM_POSE_S or not telemetry_fresh or self._yaw_offset is None:
            ahead = self.estimator.look_ahead(t_act, min(t_act, t_pose + MAX_MODEL_EXTRAPOLATION_S))
            assert ahead is not None  # initialised
            return ahead
        assert telemetry is not None
        estimate = self.estimator.predict(t_act)
        assert estimate is not None
        half = 0.5 * self._yaw_offset
        align = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])  # about down
        turn = quaternion_from_rotation_vector(self._last_rates * (t_act - self.session.attitude_time_s))
        q = quaternion_multiply(quaternion_multiply(align, np.array(telemetry)), turn)
        self.counters["attitude_from_telemetry"] += 1
        q = q / math.sqrt(float(q @ q))
        return Estimate(estimate.position_ned_m, estimate.velocity_ned_m_s, q if q[0] >= 0 else -q)

    def _learn_yaw_offset(self, now: float) -> None:
        """Yaw of the mocap frame minus the vehicle's own yaw, learnt once a tick while both the
        newest pose and the attitude telemetry are fresh, low-passed over YAW_OFFSET_TIME_S."""
        telemetry = self.session.q_wxyz
        estimator = self.estimator
        if (
            telemetry is None
            or not estimator.initialised
            or now - estimator.last_arrival_s > YAW_OFFSET_FRESH_S
            or now - self.session.attitude_time_s > YAW_OFFSET_FRESH_S
        ):
            return
        mocap_yaw = yaw_of(*estimator.fleet.q_wxyz[estimator.row].tolist())
        vehicle_yaw = yaw_of(*telemetry)
        offset = math.atan2(math.sin(mocap_yaw - vehicle_yaw), math.cos(mocap_yaw - vehicle_yaw))
        if self._yaw_offset is None:
            self._yaw_offset = offset
        else:
            error = math.atan2(math.sin(offset - self._yaw_offset), math.cos(offset - self._yaw_offset))
            self._yaw_offset += (1.0 - math.exp(-(now - self._yaw_learnt_s) / YAW_OFFSET_TIME_S)) * error
        self._yaw_learnt_s = now

    def _descend_setpoint(self) -> tuple[tuple[float, float, float], float]:
        """Level the vehicle from its own attitude telemetry and sink below hover thrust."""
        q = self.session.q_wxyz or (1.0, 0.0, 0.0, 0.0)
        roll, pitch, _ = euler_from_quaternion(np.array(q))
        gain = 4.0
        vehicle = self.settings.vehicle
        thrust = vehicle.thrust_curve.normalise(self.settings.descend_thrust_fraction * vehicle.hover_thrust_n)
        return (-gain * float(roll), -gain * float(pitch), 0.0), thrust

    def _record(self, decision: Decision, now: float, record: dict[str, Any]) -> None:
        estimate = self.estimator.predict(now)
        seen = self.estimator.initialised
        capture = self.estimator.last_capture_s if seen else None
        arrival = self.estimator.last_arrival_s if seen else None
        self.last_sent_capture_s = capture if decision.output is not Output.NOTHING else None
        phase = self._phase_at(now) or ""
        self.last_record = TickRecord(
            now,
            decision.state.value,
            phase,
            None if estimate is None else estimate.position_ned_m,
            None if estimate is None else estimate.velocity_ned_m_s,
            record["reference"],
            record["rates"],
            record["thrust"],
            capture,
            float("inf") if capture is None else now - capture,
            record["u"],
            self._mocap_rejected(),
            self.session.connected,
            self.session.mode,
            arrival,
        )
        if len(self._records) == RECORD_BUFFER:
            self.counters["log_records_dropped"] += 1  # nobody drained them: the oldest goes
        self._records.append(self.last_record)

    def _mocap_rejected(self) -> int:
        """Poses counted against this vehicle, every reason but ``accepted``."""
        counters = self.ingest.counters
        return counters.total() - counters["accepted"]

    def next_record(self) -> TickRecord | None:
        """The oldest tick record not yet taken (the daemon streams them to the flight log)."""
        return self._records.popleft() if self._records else None

    @property
    def link_latency_s(self) -> float:
        """The one-way latency the look-ahead assumes: configured, or measured, or the fallback."""
        if self.settings.link_latency_s is not None:
            return self.settings.link_latency_s
        measured = self.session.one_way_latency_s
        return FALLBACK_LATENCY_S if measured is None else min(measured, MAX_MEASURED_LATENCY_S)

    def status(self) -> dict[str, Any]:
        """A JSON-ready status (published at ~10 Hz by the daemon)."""
        last = self.last_record.to_json() if self.last_record is not None else {}
        return {
            "state": self.supervisor.state.value,
            "reason": self.supervisor.reason,
            "mode": list(self.session.mode) if self.session.mode else None,
            "mode_name": self.settings.autopilot.mode_name(self.session.mode) if self.session.mode else None,
            "autopilot": self.settings.autopilot.name,
            "armed": self.session.armed,
            "connected": self.session.connected,
            "prepared": self.session.prepared,
            "tick": last,
            "mocap": dict(self.ingest.counters),
            "estimator": dict(self.estimator.counters),
            "link": dict(self.session.counters),
            "link_latency_s": round(self.link_latency_s, 4),
        }
