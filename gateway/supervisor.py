"""The supervisor: the explicit state machine that decides what the gateway sends. Pure.

Theory of operation (docs/gateway.md draws it):

  DISCONNECTED --vehicle heartbeat + fresh mocap + estimate--> CONNECTED
  CONNECTED    --start--> ARMING: stream idle setpoints, then request OFFBOARD, confirm it from
                 HEARTBEAT, then arm                      (refusal or 5 s timeout: back to CONNECTED;
                 the core then sends a disarm, since an abandoned ARM may still land)
  ARMING       --armed in OFFBOARD--> TAKEOFF --mission past 'takeoff'--> TRACKING
               (after 'arm' instead of 'start': --> ARMED, idle on the ground, until 'start';
                PX4 disarms it after COM_DISARM_PRFLT, which returns it to CONNECTED)
  TRACKING     --hold--> HOLD --resume--> TRACKING (the mission clock pauses while holding)
  HOLD/TRACKING --track (goto, trajectory)--> TRACKING on the new reference
  TRACKING/HOLD/TAKEOFF --land, the mission's 'land' phase, geofence, divergence--> LANDING
  LANDING      --on the ground or disarmed--> LANDED  (arm / start fly it again, as from CONNECTED)
  any flying state --mocap stale > descend_after_s--> DESCENDING (level, below-hover thrust)
  any armed state  --vehicle leaves OFFBOARD (its failsafe or a pilot), falls silent, or
                 restarts (its boot clock went back)--> STOPPED  (DESCENDING included: nothing
                 is streamed to a vehicle that is gone; a restarted one flies again on 'start')
  any state        --estop--> STOPPED (kill); --internal fault--> STOPPED (stream stops)
  ENGAGING     --land--> LANDING (a shutdown lands a vehicle it was taking over)
  CONNECTED/STOPPED --start while the vehicle already flies (PX4's failsafe, a restarted gateway),
                 or take_over (this gateway became its owner: gateway/ownership.py)-->
                 ENGAGING: stream a hold at the present position from hover thrust (no thrust
                 jump), request OFFBOARD, and once it is confirmed -> HOLD (5 s timeout: STOPPED)
  any streaming state --relinquish (another gateway owns the vehicle)--> STOPPED

Commands. Each queued command gets a ``Verdict`` in the Decision of the tick that takes it:
accepted (it changed what the supervisor does) or refused with the reason; nothing is
silently ignored. estop wins over anything queued with it in the same tick: the tick ends in
STOPPED with the kill, and every other command of that tick is refused.

What it never does: keep streaming a stale setpoint (STOPPED and LANDED send nothing, so PX4's
own failsafe takes over), fight a vehicle that left OFFBOARD, take control without a command.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum, StrEnum

from gateway.phases import LANDING_PHASES, Phase


class State(Enum):
    """Supervisor states."""

    DISCONNECTED = "disconnected"
    CONNECTED = "connected"
    ARMING = "arming"
    ENGAGING = "engaging"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    TRACKING = "tracking"
    HOLD = "hold"
    LANDING = "landing"
    LANDED = "landed"
    DESCENDING = "descending"
    STOPPED = "stopped"


class Output(Enum):
    """What goes out on the setpoint stream this tick."""

    NOTHING = "nothing"
    IDLE = "idle"  # zero rates, idle thrust: the stream PX4 wants before OFFBOARD
    CONTROL = "control"  # the MPC's setpoint for the active reference
    DESCEND = "descend"  # level, below-hover thrust, no mocap needed


FLYING = (State.TAKEOFF, State.TRACKING, State.HOLD, State.LANDING)
IN_AIR = (*FLYING, State.ENGAGING, State.DESCENDING)
"""A vehicle in one of these states may be in the air: a shutdown lands it before exiting."""


class Command(StrEnum):
    """What the supervisor is told (the core turns the operator's takeoff into START and goto and
    trajectory into TRACK: follow the new reference it built)."""

    ARM = "arm"
    START = "start"
    HOLD = "hold"
    RESUME = "resume"
    TRACK = "track"
    LAND = "land"
    ESTOP = "estop"
    TAKE_OVER = "take_over"
    """This gateway became the vehicle's owner (gateway/ownership.py): fly it from a hold if it is in the air."""


STREAMING = {
    State.ARMING: Output.IDLE,
    State.ENGAGING: Output.CONTROL,
    State.ARMED: Output.IDLE,
    State.TAKEOFF: Output.CONTROL,
    State.TRACKING: Output.CONTROL,
    State.HOLD: Output.CONTROL,
    State.LANDING: Output.CONTROL,
    State.DESCENDING: Output.DESCEND,
}


@dataclass(frozen=True, slots=True)
class Observation:
    """What the supervisor knows at one tick."""

    now: float
    vehicle_connected: bool
    vehicle_offboard: bool
    vehicle_armed: bool
    vehicle_on_ground: bool
    mode_confirmed: bool
    arm_refused: bool
    mocap_age_s: float
    estimate_ok: bool
    inside_geofence: bool
    mission_phase: Phase | None
    """The mission's segment now (None: no mission)."""
    vehicle_restarted: bool = False
    """The session saw the vehicle's boot clock go back since the last tick."""


ACTIVE = (State.ARMING, State.ARMED, *IN_AIR)
"""States that command the vehicle: a vehicle restart ends every one of them (and LANDED)."""


@dataclass(frozen=True, slots=True)
class SupervisorSettings:
    """Timings and limits."""

    stream_before_offboard_s: float = 0.5
    arming_timeout_s: float = 5.0
    mocap_fresh_s: float = 0.1
    descend_after_s: float = 0.5


@dataclass(frozen=True, slots=True)
class Verdict:
    """What became of one operator command."""

    command: Command
    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class Decision:
    """The supervisor's verdict for one tick: what to stream, and requests for the session."""

    state: State
    output: Output
    request_offboard: bool = False
    request_arm: bool = False
    request_kill: bool = False
    reason: str = ""
    verdicts: tuple[Verdict, ...] = ()


@dataclass(slots=True)
class Supervisor:
    """The state machine (see the module docstring)."""

    settings: SupervisorSettings = field(default_factory=SupervisorSettings)
    state: State = State.DISCONNECTED
    entered_s: float = 0.0
    reason: str = ""
    _commands: list[Command] = field(default_factory=list)
    _offboard_requested: bool = False
    _arm_requested: bool = False
    _arm_only: bool = False
    hold_started_s: float | None = None
    paused_s: float = 0.0
    transitions: list[tuple[float, State, State, str]] = field(default_factory=list)
    _answers: dict[Command, tuple[bool, str]] = field(default_factory=dict)

    def command(self, name: Command | str) -> None:
        """Queue a command (a Command or its name; ValueError for anything else); the next
        ``step`` answers it with a Verdict."""
        try:
            self._commands.append(Command(name))
        except ValueError:
            raise ValueError(f"unknown command {name!r}; known: {', '.join(Command)}") from None

    def stand_down(self, now: float, why: str) -> bool:
        """Shutting down on the ground: ARMING or ARMED stop (the caller disarms); True if it did."""
        if self.state in (State.ARMING, State.ARMED):
            self._go(State.STOPPED, now, why)
            return True
        return False

    def relinquish(self, now: float, why: str) -> bool:
        """Another gateway owns the vehicle now (gateway/ownership.py): stop streaming at once, as
        STOPPED does; True if this one was streaming. It flies again on TAKE_OVER or start."""
        if self.state in STREAMING:
            self._go(State.STOPPED, now, f"ownership lost: {why}")
            return True
        return False

    def fault(self, now: float, why: str) -> None:
        """An internal fault (exception, NaN, overrun): stop streaming at once."""
        self._go(State.STOPPED, now, f"internal fault: {why}")

    def _go(self, state: State, now: float, reason: str) -> None:
        if state is not self.state:
            self.transitions.append((now, self.state, state, reason))
            self.state, self.entered_s, self.reason = state, now, reason
            self._offboard_requested = self._arm_requested = False
            if state is State.HOLD:
                self.hold_started_s = now
            elif self.hold_started_s is not None:
                self.paused_s += now - self.hold_started_s
                self.hold_started_s = None

    def mission_time(self, now: float) -> float:
        """Time on the mission clock: wall time minus the time spent holding."""
        held = 0.0 if self.hold_started_s is None else now - self.hold_started_s
        return now - self.paused_s - held

    def step(self, o: Observation) -> Decision:
        """Advance the state machine by one tick; every command queued since the last one gets a Verdict."""
        commands, self._commands = self._commands, []
        if Command.ESTOP in commands:
            self._go(State.STOPPED, o.now, "emergency stop")
            verdicts = tuple(
                Verdict(c, True, "emergency stop")
                if c is Command.ESTOP
                else Verdict(c, False, "refused: estop in the same tick")
                for c in commands
            )
            return Decision(
                self.state, Output.NOTHING, request_kill=o.vehicle_armed, reason=self.reason, verdicts=verdicts
            )
        self._answers = {}
        if o.vehicle_restarted and self.state in (*ACTIVE, State.LANDED):
            # LANDED too: the restarted autopilot's first HEARTBEAT (disarmed) can arrive before its
            # first boot-clock message, and a DESCENDING vehicle seen disarmed is taken as landed.
            # Either way the vehicle is a new boot the gateway has never flown: let go of it.
            self._go(State.STOPPED, o.now, "the vehicle restarted (its boot clock went back): on the ground")
        decision = self._advance(o, commands)
        if not commands:  # most ticks: nothing was asked, so nothing to answer
            return decision
        verdicts = tuple(
            Verdict(c, *self._answers.get(c, (False, f"{c} refused: not possible in state {decision.state.value}")))
            for c in commands
        )
        return replace(decision, verdicts=verdicts)

    def _took(self, command: Command, state: State, now: float, reason: str) -> None:
        """``command`` is acted on: go to ``state``."""
        self._go(state, now, reason)
        self._answers[command] = (True, reason)

    def _refused(self, command: Command, why: str) -> None:
        self.reason = why
        self._answers[command] = (False, why)

    def _advance(self, o: Observation, commands: list[Command]) -> Decision:
        s, now = self.settings, o.now
        if self.state is State.DISCONNECTED:
            if o.vehicle_connected and o.mocap_age_s < s.mocap_fresh_s and o.estimate_ok:
                self._go(State.CONNECTED, now, "vehicle and mocap up")
        elif self.state in (State.CONNECTED, State.LANDED) and Command.ARM in commands and not o.vehicle_armed:
            if o.vehicle_connected and o.mocap_age_s < s.mocap_fresh_s and o.estimate_ok:
                self._arm_only = True
                self._took(Command.ARM, State.ARMING, now, "arm")
            else:
                self._refused(Command.ARM, "arm refused: no vehicle or no fresh mocap estimate")
        elif self.state is State.ARMED:
            if not o.vehicle_armed or not o.vehicle_offboard:
                self._go(State.CONNECTED, now, "disarmed on the ground")
            elif Command.START in commands:
                self._took(Command.START, State.TAKEOFF, now, "take-off")
        elif self.state in (State.CONNECTED, State.STOPPED, State.LANDED) and Command.TAKE_OVER in commands:
            if not (o.vehicle_connected and o.mocap_age_s < s.mocap_fresh_s and o.estimate_ok):
                self._refused(Command.TAKE_OVER, "take-over: no vehicle or no fresh mocap estimate; not flown")
            elif o.vehicle_armed and not o.vehicle_on_ground:
                self._took(Command.TAKE_OVER, State.ENGAGING, now, "taking over a flying vehicle from its last owner")
            else:
                self._refused(Command.TAKE_OVER, "take-over: the vehicle is on the ground; nothing to fly")
        elif self.state in (State.CONNECTED, State.STOPPED, State.LANDED) and Command.START in commands:
            if not (o.vehicle_connected and o.mocap_age_s < s.mocap_fresh_s and o.estimate_ok):
                self._refused(Command.START, "start refused: no vehicle or no fresh mocap estimate")
            elif o.vehicle_armed and not o.vehicle_on_ground:
                self._took(Command.START, State.ENGAGING, now, "start: taking over a flying vehicle")
            elif not o.vehicle_armed:
                self._took(Command.START, State.ARMING, now, "start")
            else:
                self._refused(
                    Command.START, "start refused: the vehicle is armed on the ground under another controller"
                )
        elif self.state is State.CONNECTED:
            if not o.vehicle_connected:
                self._go(State.DISCONNECTED, now, "vehicle silent")
        elif self.state is State.ENGAGING:
            if Command.LAND in commands:
                self._took(Command.LAND, State.LANDING, now, "land")
            elif o.vehicle_offboard and o.mode_confirmed:
                self._go(State.HOLD, now, "engaged in OFFBOARD")
            elif now - self.entered_s > s.arming_timeout_s or not o.vehicle_armed:
                self._go(State.STOPPED, now, "engaging failed: OFFBOARD not confirmed")
        elif self.state is State.ARMING:
            self._arming(o)
        elif self.state in FLYING:
            self._flying(o, commands)
        elif self.state is State.DESCENDING:
            self._descending(o)
        request_offboard = request_arm = False
        if (
            self.state is State.ENGAGING
            and now - self.entered_s >= s.stream_before_offboard_s
            and not self._offboard_requested
        ):
            request_offboard = self._offboard_requested = True
        if self.state is State.ARMING:
            if now - self.entered_s >= s.stream_before_offboard_s and not self._offboard_requested:
                request_offboard = self._offboard_requested = True
            # Arm only once this ARMING has streamed and asked for OFFBOARD itself: a vehicle still in
            # OFFBOARD from an earlier flight would otherwise be asked to arm before any setpoint.
            ready = self._offboard_requested and not request_offboard
            if ready and o.mode_confirmed and o.vehicle_offboard and not self._arm_requested:
                request_arm = self._arm_requested = True
        return Decision(
            self.state, STREAMING.get(self.state, Output.NOTHING), request_offboard, request_arm, False, self.reason
        )

    def _arming(self, o: Observation) -> None:
        now = o.now
        if o.arm_refused:
            self._go(State.CONNECTED, now, "arming refused by the vehicle")
        elif o.vehicle_armed and o.vehicle_offboard:
            arm_only, self._arm_only = self._arm_only, False
            self._go(State.ARMED if arm_only else State.TAKEOFF, now, "armed in OFFBOARD")
        elif now - self.entered_s > self.settings.arming_timeout_s:
            self._go(State.CONNECTED, now, "arming timed out")
        elif not o.vehicle_connected:
            self._go(State.DISCONNECTED, now, "vehicle silent")

    def _descending(self, o: Observation) -> None:
        if o.vehicle_on_ground or not o.vehicle_armed:
            self._go(State.LANDED, o.now, "descended without mocap")
        elif not o.vehicle_connected:
            self._go(State.STOPPED, o.now, "the vehicle fell silent while descending: its own failsafe flies it")
        elif not o.vehicle_offboard:
            self._go(State.STOPPED, o.now, "the vehicle left OFFBOARD while descending: not fought")

    def _flying(self, o: Observation, commands: list[Command]) -> None:
        now = o.now
        if self.state is State.LANDING and (
            not o.vehicle_armed or (o.vehicle_on_ground and o.mission_phase is Phase.TOUCHDOWN)
        ):
            self._go(State.LANDED, now, "on the ground")
        elif not o.vehicle_connected:
            self._go(State.STOPPED, now, "the vehicle fell silent: its own failsafe flies it")
        elif not o.vehicle_armed:
            self._go(State.STOPPED, now, "the vehicle disarmed")
        elif not o.vehicle_offboard:
            self._go(State.STOPPED, now, "the vehicle left OFFBOARD (its failsafe or a pilot): not fought")
        elif o.mocap_age_s > self.settings.descend_after_s:
            self._go(State.DESCENDING, now, f"mocap stale for {o.mocap_age_s:.2f} s")
        elif self.state is State.LANDING:
            return
        elif not o.inside_geofence or not o.estimate_ok:
            self._go(State.LANDING, now, "geofence" if not o.inside_geofence else "estimate diverged")
        elif Command.LAND in commands:
            self._took(Command.LAND, State.LANDING, now, "land")
        elif o.mission_phase in LANDING_PHASES and self.state is not State.HOLD:
            self._go(State.LANDING, now, "land")
        elif Command.HOLD in commands and self.state in (State.TRACKING, State.TAKEOFF):
            self._took(Command.HOLD, State.HOLD, now, "hold")
        elif Command.RESUME in commands and self.state is State.HOLD:
            self._took(Command.RESUME, State.TRACKING, now, "resume")
        elif Command.TRACK in commands and self.state in (State.HOLD, State.TRACKING):
            self._took(Command.TRACK, State.TRACKING, now, "track")
            self.reason = "track"
        elif self.state is State.TAKEOFF and o.mission_phase not in (Phase.TAKEOFF, None):
            self._go(State.TRACKING, now, "airborne")
