"""Errors of the mocap package, each saying whose fault it was."""

from __future__ import annotations


class MocapConfigError(ValueError):
    """A config file that cannot be used: names the file, the key and the rule broken."""

    def __init__(self, file: str, key: str, rule: str) -> None:
        self.file, self.key, self.rule = file, key, rule
        super().__init__(f"{file}: {key}: {rule}")


class PoseDecodeError(ValueError):
    """Bytes that are not a pose in the claimed encoding (the sender's fault)."""
