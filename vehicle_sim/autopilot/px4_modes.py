"""PX4's flight modes as the MAVLink side sees them, and what each needs to run.

custom_mode = (sub << 24) | (main << 16) (px4-conformance.md section 1). DESCEND is PX4's
internal last-resort descent; it is reported as AUTO.LAND. The fallback chain is the one PX4's
failsafe walks down when a mode cannot run: PosCtrl -> AltCtrl -> Stab -> Hold -> RTL -> Land ->
Descend -> Terminate.
"""

from __future__ import annotations

from enum import Enum


class Mode(Enum):
    """A flight mode with its PX4 (main, sub) mode numbers."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)
    TERMINATION = (10, 0)
    DESCEND = (4, 6, "descend")  # reported as AUTO.LAND; the tag keeps the member distinct

    @property
    def main(self) -> int:
        """PX4 main mode number."""
        return int(self.value[0])

    @property
    def sub(self) -> int:
        """PX4 sub mode number."""
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode."""
        return (self.sub << 24) | (self.main << 16)

    @property
    def needs_local_position(self) -> bool:
        """Modes that hold or fly to positions."""
        return self in (Mode.POSCTL, Mode.TAKEOFF, Mode.HOLD, Mode.MISSION, Mode.RTL, Mode.LAND)

    @property
    def is_auto(self) -> bool:
        """AUTO main mode (base_mode gets AUTO | GUIDED | STABILIZE)."""
        return self.main == 4


FALLBACK_CHAIN = (
    Mode.POSCTL,
    Mode.ALTCTL,
    Mode.STABILIZED,
    Mode.HOLD,
    Mode.RTL,
    Mode.LAND,
    Mode.DESCEND,
    Mode.TERMINATION,
)


def mode_from_numbers(main: int, sub: int) -> Mode | None:
    """The mode a DO_SET_MODE (custom) asks for, or None when PX4 would reject it."""
    # AUTO with sub 0 is MISSION; sub modes of other main modes (POSCTL's Orbit, Slow) fly as the main mode.
    wanted = (4, 4 if sub == 0 else sub) if main == 4 else (main, 0)
    for mode in Mode:
        if mode is not Mode.DESCEND and (mode.main, mode.sub) == wanted:
            return mode
    return None
