"""Mission phase names: what the missions of gateway/references.py call their segments, and what
the supervisor and the core act on. One contract instead of strings that must match in three
modules. A StrEnum, so a phase is its own name in the flight log, the status and plots."""

from __future__ import annotations

from enum import StrEnum


class Phase(StrEnum):
    """A mission segment's name."""

    TAKEOFF = "takeoff"
    HOVER = "hover"
    STEP = "step"
    HOLD_STEP = "hold_step"
    LEAD_IN = "lead_in"
    FIGURE8 = "figure8"
    CIRCLE = "circle"
    LEAD_OUT = "lead_out"
    HOVER_END = "hover_end"
    LAND = "land"
    TOUCHDOWN = "touchdown"
    GOTO = "goto"
    HOLD = "hold"


LANDING_PHASES = frozenset({Phase.LAND, Phase.TOUCHDOWN})
"""The mission's own way down: LANDING follows it instead of planning a descent of its own."""
