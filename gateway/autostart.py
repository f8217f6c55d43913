"""``mission.autostart``: start the mission once the vehicle and mocap are up, and try again when
an attempt falls through on the ground. Pure: the caller passes the supervisor's state and time.

Why retry: the first ``start`` can be refused (mocap not fresh at that very tick), and an arming
can fall back to CONNECTED (the vehicle refused, or the OFFBOARD/arm exchange timed out on a lossy
link). A user who set autostart expects the flight, so each such attempt is retried, up to
``attempts`` in all, each logged by the caller, after a wait that doubles from ``retry_s`` (1, 2,
4, 8 s): on a lossy link an ARM can land after the attempt gave up and the disarm sent after it be
lost, leaving the vehicle armed on the ground, where ``start`` is refused until PX4 disarms it by
itself (COM_DISARM_PRFLT, 10 s); retries spread over more than that outlast it (seen in the fault
matrix at 40% loss both ways: three attempts a second apart were all spent within 8 s). Once the
vehicle has left the ground, or every attempt is spent, autostart never acts again: a landed or
stopped vehicle flies again only on an operator's command.
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.supervisor import IN_AIR, State


@dataclass(slots=True)
class Autostart:
    """One vehicle's autostart (see the module docstring)."""

    retry_s: float = 1.0
    attempts: int = 5
    tried: int = 0
    done: bool = False
    delay_s: float = 0.0
    """The wait before the next attempt, as last scheduled (for the caller's log line)."""
    _ticket: int | None = None
    _accepted: bool = False
    _next_s: float = 0.0

    def due(self, state: State, now: float) -> bool:
        """Whether to send ``start`` now (then call ``issued`` with its ticket)."""
        if self.done or self._ticket is not None or state is not State.CONNECTED or now < self._next_s:
            return False
        if self.tried >= self.attempts:
            self.done = True
            return False
        return True

    def issued(self, ticket: int) -> None:
        """The caller sent ``start``; its reply will carry ``ticket``."""
        self._ticket, self._accepted = ticket, False
        self.tried += 1

    def replied(self, ticket: int, reply: dict[str, str], now: float) -> str | None:
        """A command's reply; the reason if it refused this autostart's ``start`` (retried later)."""
        if ticket != self._ticket:
            return None
        if "refused" in reply:
            self._ticket = None
            self._retry_after(now)
            return reply.get("reason", "refused")
        self._accepted = True
        return None

    def observe(self, state: State, now: float) -> str | None:
        """The supervisor's state after a tick; a reason when an accepted attempt fell back to the ground."""
        if state in IN_AIR:
            self.done = True
            return None
        if self._accepted and state is State.CONNECTED:
            self._ticket, self._accepted = None, False
            self._retry_after(now)
            return "the attempt fell back to CONNECTED"
        return None

    def _retry_after(self, now: float) -> None:
        self.delay_s = self.retry_s * 2.0 ** max(self.tried - 1, 0)
        self._next_s = now + self.delay_s
