"""Errors of vehicle_sim, each saying whose fault it was."""

from __future__ import annotations


class SimConfigError(ValueError):
    """A config file that cannot be used: names the file, the key and the rule broken."""

    def __init__(self, file: str, key: str, rule: str) -> None:
        self.file, self.key, self.rule = file, key, rule
        super().__init__(f"{file}: {key}: {rule}")
