"""Provisioning a vehicle's MAVLink signing key with SETUP_SIGNING: sans-IO, pymavlink as the codec.

Theory of operation.
  WAITING    listen for the target's HEARTBEAT (signed or not: a vehicle without a key cannot sign).
             Signed with the key already -> PROVISIONED, nothing sent. Armed -> REFUSED (PX4 takes
             SETUP_SIGNING only while disarmed). Disarmed -> SENDING.
  SENDING    SETUP_SIGNING to the target (key, timestamp = the wall clock), again every second,
             three times at most; it is a message, not a command: PX4 never ACKs it. A HEARTBEAT
             signed with the key -> PROVISIONED; no signed one 1 s after the last try -> FAILED.
  Silent for ``timeout_s`` in WAITING -> FAILED.
What it never does: send the key before it has heard the vehicle disarmed, or on its own decide
that a link is trusted (the caller, ``python -m gateway.provision``, checks the config says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

from pymavlink.dialects.v20 import common as mav

from gateway.mavlink_session import GATEWAY_COMPID, GATEWAY_SYSID
from mhg_common.mavlink_signing import SigningState

RESEND_S = 1.0
ATTEMPTS = 3


class Phase(Enum):
    """Where the exchange is."""

    WAITING = "waiting"
    SENDING = "sending"
    PROVISIONED = "provisioned"
    REFUSED = "refused"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class Outcome:
    """How it ended, in words for the operator."""

    phase: Phase
    reason: str


class _Sink:
    def write(self, data: bytes) -> None:
        del data


class SigningProvisioner:
    """One SETUP_SIGNING exchange (see the module docstring)."""

    def __init__(
        self,
        key: bytes,
        target_sysid: int,
        now: float,
        wall_clock_10us: int,
        own_sysid: int = GATEWAY_SYSID,
        own_compid: int = GATEWAY_COMPID,
        timeout_s: float = 10.0,
    ) -> None:
        self._key, self._target, self._stamp = key, target_sysid, wall_clock_10us
        self._codec = mav.MAVLink(_Sink(), srcSystem=own_sysid, srcComponent=own_compid)
        self._codec.robust_parsing = True
        self._check = SigningState(key)
        self.phase = Phase.WAITING
        self.reason = ""
        self._deadline_s = now + timeout_s
        self._attempts = 0
        self._next_send_s = math.inf
        self._out: list[bytes] = []

    @property
    def outcome(self) -> Outcome | None:
        """The result once the exchange has ended, else None."""
        done = self.phase in (Phase.PROVISIONED, Phase.REFUSED, Phase.FAILED)
        return Outcome(self.phase, self.reason) if done else None

    def receive_datagram(self, data: bytes, now: float) -> None:
        """Frames from the vehicle's link; only the target's HEARTBEATs matter."""
        try:
            messages = self._codec.parse_buffer(data) or []
        except mav.MAVError:
            return
        for message in messages:
            if message.get_type() == "HEARTBEAT" and message.get_srcSystem() == self._target:
                self._on_heartbeat(message, now)

    def _on_heartbeat(self, message: Any, now: float) -> None:
        if message.get_srcComponent() != 1:
            return
        signed = self._check.check(bytes(message.get_msgbuf())) is None
        if self.phase is Phase.SENDING and signed:
            self.phase, self.reason = Phase.PROVISIONED, "the vehicle now signs with the key"
        elif self.phase is Phase.WAITING:
            if signed:
                self.phase, self.reason = Phase.PROVISIONED, "already provisioned: the vehicle signs with this key"
            elif message.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED:
                self.phase, self.reason = Phase.REFUSED, "the vehicle is armed: PX4 takes SETUP_SIGNING only disarmed"
            else:
                self.phase, self._next_send_s = Phase.SENDING, now

    def get_timer(self) -> float:
        """When ``handle_timer`` must next run."""
        return min(self._deadline_s, self._next_send_s) if self.outcome is None else math.inf

    def handle_timer(self, now: float) -> None:
        """Send (and re-send) SETUP_SIGNING, or give up."""
        if self.phase is Phase.WAITING and now >= self._deadline_s:
            self.phase, self.reason = Phase.FAILED, f"no heartbeat from system {self._target}"
        elif self.phase is Phase.SENDING and now >= self._next_send_s:
            if self._attempts >= ATTEMPTS:
                self.phase = Phase.FAILED
                self.reason = f"no signed heartbeat after {ATTEMPTS} SETUP_SIGNING (is a different key active?)"
                return
            message = self._codec.setup_signing_encode(self._target, 1, list(self._key), self._stamp)
            self._out.append(bytes(message.pack(self._codec)))
            self._codec.seq = (self._codec.seq + 1) % 256
            self._attempts += 1
            self._next_send_s = now + RESEND_S

    def datagrams_to_send(self) -> list[bytes]:
        """Frames to send to the vehicle."""
        out, self._out = self._out, []
        return out
