"""Who flies a vehicle when several gateways may: one owner per vehicle, the rest on standby. Pure.

Gateways on several hosts meet on Zenoh (docs/scale-out.md). The owner of a vehicle holds the
liveliness token ``gateway/<vehicle>/alive/<gateway id>/<claim>``; every gateway that may fly the
vehicle watches ``gateway/<vehicle>/alive/**``. Zenoh removes a token when its holder's session
ends, or when the router that carried it hears nothing from that session for its lease, so the
standbys see an owner's death (a closed connection: milliseconds; a hung or cut-off host: one
lease) without a protocol of ours. What this module adds is the ownership rule:

* **Claims are ordered.** ``claim`` is a number no smaller than the wall clock in milliseconds
  and larger than every claim this gateway has seen for the vehicle: a later claim outranks an
  earlier one, and equal claims are ordered by gateway id (the smaller id wins). A gateway whose
  token is outranked yields at once; so a returning old owner (its session back after a partition
  or a freeze, its token re-declared by Zenoh) never takes a vehicle back: its claim is older.
* **A primary claims a free vehicle when it starts**: after ``settle_s`` of listening (what Zenoh
  delivers of the tokens already held), if no other gateway holds one. A standby never claims at
  start: it takes over only when it has seen the vehicle's owner go (every token gone, and still
  gone ``grace_s`` later: a client moving to its next router re-declares its token within
  milliseconds, and that is no death), or when told (``claim``).
* **Claiming takes ``settle_s``**: the new owner streams nothing until its token has been out
  that long without a better claim appearing (two standbys seeing the same death both claim; one
  yields before either streams).
* **Standbys show themselves**: a gateway standing by holds the token
  ``gateway/<vehicle>/alive/<gateway id>/standby``, so the owner knows whether anyone could take
  the vehicle over.
* **An owner that hears no router for ``grace_s`` is cut off** (a client moving to its next
  router hears none for a few milliseconds) and, if it knows a standby, yields at once: it can no
  longer prove it holds the vehicle, and its routers will drop its token within its lease, after
  which the standby claims. Its lease must therefore be longer than the routers' lease plus
  ``grace_s`` plus how often the caller reports routers (docs/scale-out.md gives the figures).
  Back on Zenoh it is a standby. An owner that knows no standby flies on (there is nobody to
  split the vehicle with; a lone gateway rides out a router restart as it always did), and a
  standby never claims a vehicle whose owner it did not see go, so none appears behind it. A
  standby counts as known for ``STANDBY_MEMORY_S`` after its token went: a partition takes the
  other side's tokens from this gateway's view a moment before it knows it is cut off.
* **``release``** yields on purpose: the operator's way to hand a vehicle to a standby (the standby
  sees the token go and takes over, as from a death).

The caller (gateway/io/daemon.py) declares and undeclares the tokens as ``mine`` and
``standby_token`` say, feeds the tokens Zenoh reports, and acts on ``take_events``: ``Took``
(start flying: take over a vehicle in the air from a hold) and ``Lost`` (stop streaming now).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

TOKEN_PREFIX = "gateway/{vehicle}/alive"
"""The vehicle's liveliness tokens live below this key (DESIGN.md §2)."""
STANDBY_MEMORY_S = 5.0
"""How long a standby counts as known after its token went: a partition removes the other side's
tokens from this gateway's view a moment before it knows it is cut off, and the standby is still
there (the safe side: an owner that yields for nothing leaves the vehicle to its failsafe)."""


class Role(StrEnum):
    """What a gateway's config says it is for a vehicle."""

    PRIMARY = "primary"
    STANDBY = "standby"


class Standing(StrEnum):
    """Where this gateway stands for one vehicle now."""

    STARTING = "starting"
    """Listening for tokens already held, ``settle_s`` after joining Zenoh."""
    STANDBY = "standby"
    CLAIMING = "claiming"
    OWNER = "owner"
    CUT_OFF = "cut_off"
    """No router heard: nothing claimed, nothing flown, until one is back."""


@dataclass(frozen=True, slots=True)
class Claim:
    """One token: who holds the vehicle, and since which claim."""

    gateway_id: str
    claim: int

    def outranks(self, other: Claim) -> bool:
        """A later claim wins; equal claims go to the smaller gateway id."""
        return (self.claim, other.gateway_id) > (other.claim, self.gateway_id)

    def key(self, vehicle: str) -> str:
        return f"{TOKEN_PREFIX.format(vehicle=vehicle)}/{self.gateway_id}/{self.claim}"


@dataclass(frozen=True, slots=True)
class Standby:
    """One token: a gateway standing by for the vehicle."""

    gateway_id: str

    def key(self, vehicle: str) -> str:
        return f"{TOKEN_PREFIX.format(vehicle=vehicle)}/{self.gateway_id}/{STANDBY_CHUNK}"


STANDBY_CHUNK = "standby"


def parse_token_key(vehicle: str, key: str) -> Claim | Standby | None:
    """The claim or standby a token's key names, or None for a key that is neither (a stray, an
    old gateway's bare ``gateway/<vehicle>/alive``): those are counted by the caller, never obeyed."""
    prefix = TOKEN_PREFIX.format(vehicle=vehicle) + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) != 2 or not valid_gateway_id(parts[0]):
        return None
    if parts[1] == STANDBY_CHUNK:
        return Standby(parts[0])
    return Claim(parts[0], int(parts[1])) if parts[1].isdigit() else None


def valid_gateway_id(text: str) -> bool:
    """A gateway id is one key chunk: letters, digits, '-', '_' and '.', 1..64 of them."""
    return 0 < len(text) <= 64 and all(c.isalnum() or c in "-_." for c in text) and text.isascii()


@dataclass(frozen=True, slots=True)
class Took:
    """This gateway now owns the vehicle. ``from_owner``: a standby's takeover from an owner that
    went (fly a vehicle in the air on from a hold); otherwise a claim at start or on command (a
    vehicle in the air waits for the operator's start, as after a gateway restart)."""

    why: str
    from_owner: bool = False


@dataclass(frozen=True, slots=True)
class Lost:
    """This gateway no longer owns the vehicle: stop streaming to it now."""

    why: str


Event = Took | Lost


@dataclass(frozen=True, slots=True)
class OwnershipSettings:
    """``settle_s``: listening before a primary's first claim, and a claim's wait before it flies;
    ``grace_s``: how long an owner's tokens must stay gone before a standby takes over, and how
    long no router may be heard before a gateway counts itself cut off."""

    settle_s: float = 0.05
    grace_s: float = 0.1


class Ownership:
    """One vehicle's ownership as this gateway sees it (see the module docstring). Time is passed in:
    ``now`` is the caller's monotonic clock, ``wall_ms`` the wall clock a claim is numbered from."""

    def __init__(self, vehicle: str, gateway_id: str, role: Role, settings: OwnershipSettings, now: float) -> None:
        if not valid_gateway_id(gateway_id):
            raise ValueError(f"gateway id {gateway_id!r} is not one key chunk (letters, digits, '-', '_', '.')")
        self.vehicle, self.gateway_id, self.role, self.settings = vehicle, gateway_id, role, settings
        self.standing = Standing.STARTING
        self.since_s = now
        self.mine: Claim | None = None
        """The claim this gateway's token carries (None: it holds no token)."""
        self.others: dict[str, Claim] = {}
        """Other gateways' live claims, by gateway id."""
        self.standbys: set[str] = set()
        """Other gateways standing by for the vehicle (their standby tokens), as last heard."""
        self._standby_gone_s = -math.inf
        """When a standby's token last went."""
        self.cut_off_flying = False
        """Cut off from every router, flying on: no standby was known to take over."""
        self._unheard_since_s: float | None = None
        """Since when no router has been heard (None: one is)."""
        self.highest_seen = 0
        self._vanished_s: float | None = None
        """When the last other token went (a standby's cue), None while one is live or none went."""
        self._events: list[Event] = []
        self.owner_id: str | None = None
        """Who holds the vehicle as far as this gateway knows (itself included)."""
        self._took_over = False
        """Whether the claim out now was a standby's (the Took event says so)."""

    # -- inputs -----------------------------------------------------------------------------------

    def token_put(self, claim: Claim | Standby, now: float) -> None:
        """Zenoh reports a token (another gateway's, or this one's own after a reconnection)."""
        if isinstance(claim, Standby):
            if claim.gateway_id != self.gateway_id:
                self.standbys.add(claim.gateway_id)
            return
        self.highest_seen = max(self.highest_seen, claim.claim)
        if claim.gateway_id == self.gateway_id:
            return
        self.others[claim.gateway_id] = claim
        self._vanished_s = None
        if self.mine is not None and claim.outranks(self.mine):
            self._yield(f"outranked by {claim.gateway_id}'s claim {claim.claim}", now)
        self._update_owner()

    def token_gone(self, claim: Claim | Standby, now: float) -> None:
        """Zenoh reports a token gone (its holder's session ended or its lease ran out)."""
        if isinstance(claim, Standby):
            if claim.gateway_id in self.standbys:
                self.standbys.discard(claim.gateway_id)
                self._standby_gone_s = now
            return
        if claim.gateway_id == self.gateway_id or self.others.get(claim.gateway_id) != claim:
            return
        del self.others[claim.gateway_id]
        if not self.others:
            self._vanished_s = now
        self._update_owner()

    def claim(self, now: float, wall_ms: int) -> str | None:
        """The operator's ``claim``: None if taken (the claim is out), else why it is refused."""
        if self.standing in (Standing.OWNER, Standing.CLAIMING):
            return f"already {self.standing.value}"
        if self.standing is Standing.CUT_OFF:
            return "cut off from every Zenoh router"
        if self.others:
            holder = max(self.others.values(), key=lambda c: (c.claim, c.gateway_id))
            return f"{holder.gateway_id} owns {self.vehicle}: release it there first"
        self._claim(now, wall_ms)
        return None

    def release(self, now: float) -> str | None:
        """The operator's ``release``: None if released (a standby may take over), else why not."""
        if self.mine is None:
            return f"not the owner of {self.vehicle} (standing: {self.standing.value})"
        self._yield("released", now)
        return None

    def stalled(self, now: float, gap_s: float) -> None:
        """The caller's loop did not run for ``gap_s``, long enough that the routers may have
        dropped this gateway's token (a frozen process, a paused VM): an owner yields, since a
        standby may already fly the vehicle; Zenoh re-declaring the old token on resumption must
        not make two streamers."""
        if self.mine is not None and self._standby_known(now):
            self._yield(f"the gateway stalled {gap_s:.2f} s, past its Zenoh lease", now)

    def step(self, now: float, wall_ms: int, routers_heard: bool) -> None:
        """Advance the rule: cut-off, a primary's first claim, a standby's takeover, a claim settled."""
        if not routers_heard:
            if self._unheard_since_s is None:
                self._unheard_since_s = now
            if now - self._unheard_since_s < self.settings.grace_s:
                return  # a client moving to its next router (milliseconds) is not cut off
            if self.standing is Standing.OWNER and not self._standby_known(now):
                self.cut_off_flying = True  # nobody could take over: fly on (see the module docstring)
                return
            if self.standing is not Standing.CUT_OFF:
                if self.mine is not None:
                    self._yield("cut off from every Zenoh router", now)
                self._go(Standing.CUT_OFF, now)
                self.others.clear()
                self.standbys.clear()
                self._vanished_s = None
                self._update_owner()
            return
        self.cut_off_flying = False
        self._unheard_since_s = None
        s = self.settings
        if self.standing is Standing.CUT_OFF:
            self._go(Standing.STANDBY, now)
        elif self.standing is Standing.STARTING and now - self.since_s >= s.settle_s:
            if self.role is Role.PRIMARY and not self.others:
                self._claim(now, wall_ms)
            else:
                self._go(Standing.STANDBY, now)
        elif self.standing is Standing.STANDBY and self._vanished_s is not None and not self.others:
            if now - self._vanished_s >= s.grace_s:
                self._claim(now, wall_ms)
        elif self.standing is Standing.CLAIMING and now - self.since_s >= s.settle_s:
            self._go(Standing.OWNER, now)
            self._events.append(Took("took over", True) if self._took_over else Took("claimed"))

    def listen_from(self, now: float) -> None:
        """Count the start's listening window (``settle_s``) from ``now``. The daemon calls this
        once every declaration is made, as its loop is about to run: the tokens Zenoh delivered
        meanwhile wait on the loop, and are heard only once it runs. A window counted from the
        declaration would have run out during a long start (a fleet's declarations, a loaded
        host) and the first round would claim a vehicle another gateway owns. No effect after
        the start."""
        if self.standing is Standing.STARTING:
            self.since_s = now

    # -- outputs ----------------------------------------------------------------------------------

    @property
    def standby_token(self) -> Standby | None:
        """The standby token this gateway should hold now (while it stands by)."""
        return Standby(self.gateway_id) if self.standing is Standing.STANDBY else None

    @property
    def flies(self) -> bool:
        """Whether this gateway may stream to the vehicle now."""
        return self.standing is Standing.OWNER

    def take_events(self) -> list[Event]:
        events, self._events = self._events, []
        return events

    def next_deadline(self, now: float) -> float:
        """When ``step`` has something to do without new input (inf: nothing)."""
        s = self.settings
        if self.standing in (Standing.STARTING, Standing.CLAIMING):
            return self.since_s + s.settle_s
        if self.standing is Standing.STANDBY and self._vanished_s is not None and not self.others:
            return self._vanished_s + s.grace_s
        return math.inf

    def status(self) -> dict[str, object]:
        """For the status JSON and metrics."""
        return {
            "gateway": self.gateway_id,
            "role": self.role.value,
            "standing": self.standing.value,
            "owner": self.owner_id,
            "claim": None if self.mine is None else self.mine.claim,
            "standbys": sorted(self.standbys),
            "cut_off": self.cut_off_flying or self.standing is Standing.CUT_OFF,
        }

    # -- the rule ---------------------------------------------------------------------------------

    def _standby_known(self, now: float) -> bool:
        return bool(self.standbys) or now - self._standby_gone_s < STANDBY_MEMORY_S

    def _claim(self, now: float, wall_ms: int) -> None:
        self._took_over = self.standing is Standing.STANDBY and self._vanished_s is not None
        self.mine = Claim(self.gateway_id, max(wall_ms, self.highest_seen + 1))
        self.highest_seen = self.mine.claim
        self._vanished_s = None
        self._go(Standing.CLAIMING, now)
        self._update_owner()

    def _yield(self, why: str, now: float) -> None:
        was_owner = self.standing is Standing.OWNER
        self.mine = None
        self._go(Standing.STANDBY, now)
        if was_owner:
            self._events.append(Lost(why))
        self._update_owner()

    def _go(self, standing: Standing, now: float) -> None:
        self.standing, self.since_s = standing, now

    def _update_owner(self) -> None:
        claims = list(self.others.values()) + ([self.mine] if self.mine is not None else [])
        best = None
        for c in claims:
            if best is None or c.outranks(best):
                best = c
        self.owner_id = None if best is None else best.gateway_id
