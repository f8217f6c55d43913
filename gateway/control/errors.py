"""Errors of the control core. Expected trouble in flight (a singular Σ state) is a value, not
an exception; these are for configurations that must never fly."""

from __future__ import annotations


class ControlConfigError(ValueError):
    """A vehicle or tuning that the control core refuses; the message names the rule and the fix."""


class TuningRejected(ControlConfigError):
    """A tuning failed one of the load-time checks."""

    def __init__(self, tuning: str, vehicle: str, check: str, detail: str, advice: str) -> None:
        self.tuning = tuning
        self.vehicle = vehicle
        self.check = check
        self.detail = detail
        self.advice = advice
        super().__init__(f"tuning {tuning!r} refused for vehicle {vehicle!r}: {check}: {detail}. {advice}")
