"""The simulator core: N vehicles with physics, rate loop, PX4 endpoint and emulated radio. Sans-IO.

``advance(now)`` runs the 1 kHz physics (and the 200 Hz rate loop) up to ``now``;
``receive_datagram`` takes what arrived on a vehicle's UDP port; ``datagrams_to_send(now)`` gives
what to transmit; ``get_timer()`` says when something is next due. The same object runs on the
real-time asyncio shell (io/runner.py) and on a virtual clock in tests, where a test steps time.

Per vehicle, the offboard link (the gateway's) passes through an uplink and a downlink
LinkEmulator; the GCS link does not. Random draws (gusts, links) come from one seeded generator
per purpose, so a seed reproduces a run.

The fleet is arrays: physics, the rate loop, landed detection and the estimator's view are
computed for every vehicle at once; only the PX4 endpoints (protocol and commander) are per
vehicle. Their timers and the links' deliveries are kept in a heap keyed by the vehicle, so a
wake-up touches the vehicles that have something due, not all N.
"""

from __future__ import annotations

import functools
import heapq
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mhg_geometry.rotations import rotation_from_unit_quaternion
from vehicle_sim.autopilot.ardupilot import ArduCopterEndpoint
from vehicle_sim.autopilot.demand import Demand, DemandKind, VehicleView
from vehicle_sim.autopilot.endpoint import Address
from vehicle_sim.autopilot.px4 import Px4Endpoint
from vehicle_sim.flight_control import (
    FleetRateLoop,
    InternalCommand,
    PositionGains,
    acceleration_to_rates,
    thrust_norm_for,
)
from vehicle_sim.link import LinkEmulator, LinkProfile
from vehicle_sim.model import FloatArray, VehicleModel
from vehicle_sim.physics import (
    Environment,
    FleetParams,
    FleetState,
    total_thrust,
)
from vehicle_sim.physics import step as physics_step

PHYSICS_HZ = 400
"""RK4 at 2.5 ms: 0.2 of the fastest preset's motor time constant (hummingbird, 5 ms), where one
step's error is ~4e-4 of the motor response; at 1 kHz one vehicle's physics alone took half a
core of this 2-core host (537 us a step) and a busy neighbour made the real-time loop fall behind."""
RATE_LOOP_DIVIDER = 2  # 200 Hz
LANDED_DELAY_S = 0.3
OFFBOARD_LINK, GCS_LINK = 0, 1


@dataclass(frozen=True, slots=True, eq=False)
class VehicleSpec:
    """One vehicle: truth model, start position, MAVLink identity and ports."""

    name: str
    model: VehicleModel
    start_ned_m: FloatArray
    sysid: int
    offboard_local_port: int
    offboard_remote: Address
    gcs_local_port: int | None = None
    gcs_remote: Address | None = None


@dataclass(frozen=True, slots=True, eq=False)
class SimSettings:
    """Everything about a run that is not a vehicle."""

    uplink: LinkProfile = field(default_factory=LinkProfile)
    downlink: LinkProfile = field(default_factory=LinkProfile)
    wind_ned_m_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 2.0
    position_estimate: bool = True
    rate_feedforward: bool = False
    seed: int = 0
    signing_key: bytes | None = None
    params: dict[str, float] = field(default_factory=dict)
    autopilot: str = "px4"
    """The autopilot every vehicle speaks: "px4" or "ardupilot" (ArduCopter), vehicle_sim.autopilot."""


@dataclass(frozen=True, slots=True, eq=False)
class Truth:
    """The true state of one vehicle at sim_time_s, as published in sim/truth."""

    sim_time_s: float
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz: FloatArray
    rates_frd_rad_s: FloatArray
    thrust_n: float
    rotor_speed_rad_s: FloatArray
    armed: bool
    landed: bool


AUTOPILOTS: dict[str, type[Px4Endpoint] | type[ArduCopterEndpoint]] = {
    "px4": Px4Endpoint,
    "ardupilot": ArduCopterEndpoint,
}
"""The personalities a simulation can give its vehicles (``SimSettings.autopilot``)."""


@dataclass(slots=True)
class _Vehicle:
    spec: VehicleSpec
    endpoint: Px4Endpoint | ArduCopterEndpoint
    uplink: LinkEmulator[tuple[bytes, Address]]
    downlink: LinkEmulator[tuple[bytes, Address]]
    last_seq: int = -1


class Simulation:
    """N PX4-like vehicles (see the module docstring)."""

    def __init__(
        self,
        vehicles: list[VehicleSpec],
        settings: SimSettings,
        now: float,
        signing_clock_10us: Callable[[], int] | None = None,
    ) -> None:
        if not vehicles:
            raise ValueError("a simulation needs at least one vehicle")
        self.settings = settings
        self.dt = 1.0 / PHYSICS_HZ
        self.time_s = now
        self._t0 = now
        self._step = 0
        count = len(vehicles)
        seeds = np.random.SeedSequence(settings.seed).spawn(2 * count + 1)
        self._gust_rng = np.random.default_rng(seeds[0])
        self.params = FleetParams.of([v.model for v in vehicles])
        starts = np.array([v.start_ned_m for v in vehicles], dtype=float)
        self._x = FleetState.at_rest(starts).pack()
        self._gust = np.zeros((count, 3))
        self._env = Environment(np.tile(settings.wind_ned_m_s, (count, 1)).astype(np.float64), np.zeros((count, 3)))
        self._rate_loop = FleetRateLoop([v.model for v in vehicles], feedforward=settings.rate_feedforward)
        self._rotor_cmd = np.zeros((count, 4))
        self._touching_since_s = np.full(count, -math.inf)  # standing on the ground from the start
        self._landed = np.ones(count, dtype=bool)
        self._last_velocity = np.zeros((count, 3))
        # The scheduler: (due, vehicle) entries, the newest due per vehicle (older entries are
        # skipped when popped), and the vehicles whose endpoint queued output since the last send.
        self._heap: list[tuple[float, int]] = []
        self._scheduled = np.full(count, math.inf)
        self._dirty: set[int] = set()
        self.vehicles: list[_Vehicle] = []
        for i, spec in enumerate(vehicles):
            links: list[tuple[str, bool, Address]] = [("offboard", True, spec.offboard_remote)]
            if spec.gcs_remote is not None:
                links.append(("gcs", False, spec.gcs_remote))
            personality = AUTOPILOTS[settings.autopilot]
            endpoint = personality(
                spec.sysid,
                links,
                now,
                position_estimate=settings.position_estimate,
                signing_key=settings.signing_key,
                params={**self._airframe_params(spec.model, settings.autopilot), **settings.params},
                wall_clock_10us=signing_clock_10us,
                on_output=functools.partial(self._dirty.add, i),
                gravity_m_s2=spec.model.gravity_m_s2,
            )
            self.vehicles.append(
                _Vehicle(
                    spec,
                    endpoint,
                    LinkEmulator(settings.uplink, np.random.default_rng(seeds[2 * i + 1]), now),
                    LinkEmulator(settings.downlink, np.random.default_rng(seeds[2 * i + 2]), now),
                )
            )
            self._reschedule(i)
        self.counters: Counter[str] = Counter()
        self._publish_views(now)

    @staticmethod
    def _airframe_params(model: VehicleModel, autopilot: str) -> dict[str, float]:
        """The hover throttle and thrust curve of the airframe, in the autopilot's own parameters
        (PX4's THR_MDL_FAC and ArduPilot's MOT_THST_EXPO are the same quadratic model)."""
        hover = model.mass_kg * model.gravity_m_s2 / (4 * model.max_rotor_thrust_n)
        f = model.thrust_model_factor
        hover_norm = hover if f < 1e-9 else 2 * hover / ((1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * hover))
        if autopilot == "ardupilot":
            return {"MOT_THST_HOVER": hover_norm, "MOT_THST_EXPO": f}
        return {"MPC_THR_HOVER": hover_norm, "THR_MDL_FAC": f}

    # -- network side ---------------------------------------------------------------------------

    def receive_datagram(self, vehicle: int, link: int, data: bytes, addr: Address, now: float) -> None:
        """A datagram arrived on a vehicle's port: the offboard link goes through the uplink emulator."""
        v = self.vehicles[vehicle]
        if link == OFFBOARD_LINK:
            v.uplink.send((data, addr), now)
        else:
            v.endpoint.receive_datagram(link, data, addr, now)
        self._reschedule(vehicle)

    def datagrams_to_send(self, now: float) -> list[tuple[int, int, bytes, Address]]:
        """(vehicle, link, data, destination) ready to leave now, from the vehicles with anything due."""
        due = self._dirty
        self._dirty = set()
        heap = self._heap
        while heap and heap[0][0] <= now:
            t, i = heapq.heappop(heap)
            if t == self._scheduled[i]:
                self._scheduled[i] = math.inf
                due.add(i)
        out: list[tuple[int, int, bytes, Address]] = []
        for i in sorted(due):
            v = self.vehicles[i]
            for data, addr in v.uplink.datagrams_to_send(now):
                v.endpoint.receive_datagram(OFFBOARD_LINK, data, addr, now)
            if now >= v.endpoint.get_timer():
                v.endpoint.handle_timer(now)
            for link, data, addr in v.endpoint.datagrams_to_send():
                if link == OFFBOARD_LINK:
                    v.downlink.send((data, addr), now)
                else:
                    out.append((i, link, data, addr))
            out += [(i, OFFBOARD_LINK, data, addr) for data, addr in v.downlink.datagrams_to_send(now)]
            self._reschedule(i)
        self._dirty.clear()  # what the loop above queued has been taken
        return out

    def get_timer(self) -> float:
        """The next moment anything is due (physics step, telemetry, a datagram in flight)."""
        heap = self._heap
        while heap and heap[0][0] != self._scheduled[heap[0][1]]:
            heapq.heappop(heap)  # superseded entries
        due = self.time_s + self.dt
        if self._dirty:
            return min(due, self.time_s)
        return min(due, heap[0][0]) if heap else due

    def _reschedule(self, i: int) -> None:
        """Put vehicle i in the heap at its next due time (its endpoint's timer or a delivery)."""
        v = self.vehicles[i]
        due = v.endpoint.get_timer()
        for t in (v.uplink.get_timer(), v.downlink.get_timer()):
            if t is not None and t < due:
                due = t
        if due != self._scheduled[i]:
            self._scheduled[i] = due
            heapq.heappush(self._heap, (due, i))

    # -- physics side ---------------------------------------------------------------------------

    def push(self, vehicle: int, force_ned_n: FloatArray) -> None:
        """A constant external force (N, NED) on vehicle ``vehicle`` from now on, added to its
        physics (a tether, a steady side wind's push): for tests and benches of disturbance
        rejection. ``np.zeros(3)`` takes it away."""
        force = np.asarray(force_ned_n, dtype=np.float64)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            raise ValueError(f"a push is three finite newtons, got {force_ned_n!r}")
        self._env.external_force_n[vehicle] = force

    def advance(self, now: float) -> None:
        """Run physics steps until the simulation clock reaches ``now``."""
        while self.time_s + self.dt <= now + 1e-12:
            if self._step % RATE_LOOP_DIVIDER == 0:
                self._control(self.time_s)
            self._physics_step()
            self._step += 1
            self.time_s = self._t0 + self._step * self.dt
            if self._step % RATE_LOOP_DIVIDER == 0:
                self._publish_views(self.time_s)

    def _physics_step(self) -> None:
        s = self.settings
        if s.gust_std_m_s > 0:
            tau = s.gust_time_constant_s
            noise = self._gust_rng.normal(size=self._gust.shape)
            self._gust += -self._gust * self.dt / tau + s.gust_std_m_s * math.sqrt(2 * self.dt / tau) * noise
            np.add(s.wind_ned_m_s, self._gust, out=self._env.wind_ned_m_s)
        _, settled = physics_step(self._x, self._rotor_cmd, self.params, self._env, self.dt)
        self.counters["physics_steps"] += 1
        self._touching_since_s = np.where(settled, np.minimum(self._touching_since_s, self.time_s), np.inf)
        self._landed = self.time_s - self._touching_since_s >= LANDED_DELAY_S

    def _publish_views(self, now: float) -> None:
        """Hand each endpoint its estimator's view: rows of arrays computed once for the fleet."""
        x = self._x
        r = rotation_from_unit_quaternion(x[:, 6:10])
        velocity = x[:, 3:6].copy()
        accel_world = (velocity - self._last_velocity) / (self.dt * RATE_LOOP_DIVIDER)
        self._last_velocity = velocity
        accel_world[:, 2] -= self.params.gravity
        specific = np.einsum("bji,bj->bi", r, accel_world)  # R^T (a - g e3), body FRD
        position, q, rates = x[:, 0:3].copy(), x[:, 6:10].copy(), x[:, 10:13].copy()
        landed = self._landed.tolist()
        for i, v in enumerate(self.vehicles):
            view = VehicleView(position[i], velocity[i], q[i], rates[i], specific[i], landed[i])
            v.endpoint.update_vehicle(view, now)

    def _control(self, now: float) -> None:
        gains = PositionGains()
        loop = self._rate_loop
        for i, v in enumerate(self.vehicles):
            demand = v.endpoint.demand(now)
            if demand.kind is DemandKind.OFF:
                loop.clear(i)
                v.last_seq = -1
            elif demand.kind is DemandKind.RATES and demand.climb_m_s is None:
                if demand.setpoint_seq != v.last_seq:
                    loop.set_rates(i, demand.rates_frd_rad_s, demand.thrust_norm, now)
                    v.last_seq = demand.setpoint_seq
            else:
                rates, thrust, setpoint = self._internal_rates(i, demand, gains)
                loop.set_rates(i, rates, thrust, now, from_stream=False)
                v.last_seq = -1
                if setpoint is not None:
                    v.endpoint.attitude_setpoint_flown(setpoint.r_setpoint, setpoint.setpoint_thrust_norm, now)
        self._rotor_cmd = loop.rotor_commands(self._x[:, 10:13], self._x[:, 13:17], now)

    def _internal_rates(
        self, i: int, demand: Demand, gains: PositionGains
    ) -> tuple[FloatArray, float, InternalCommand | None]:
        """Rates and thrust for a demand the onboard controllers close themselves, with the
        position loop's attitude setpoint when one made them (None for attitude or rate demands)."""
        model = self.vehicles[i].spec.model
        p, vel, q = self._x[i, 0:3], self._x[i, 3:6], self._x[i, 6:10]
        if demand.kind in (DemandKind.ATTITUDE, DemandKind.RATES):
            r = rotation_from_unit_quaternion(q)
            if demand.kind is DemandKind.ATTITUDE:
                r_d = rotation_from_unit_quaternion(demand.q_wxyz)
                error = r_d.T @ r - r.T @ r_d
                rates = -gains.attitude_per_s * 0.5 * np.array([error[2, 1], error[0, 2], error[1, 0]])
                rates[2] += demand.rates_frd_rad_s[2]
            else:
                rates = demand.rates_frd_rad_s
            if demand.climb_m_s is None:
                return rates, demand.thrust_norm, None
            # The vertical-speed loop: NED a_z = g - (T/m) R33, with a_z = kd (v_z wanted - v_z).
            accel_down = gains.kd_per_s * (-demand.climb_m_s - vel[2])
            thrust_n = model.mass_kg * (model.gravity_m_s2 - accel_down) / max(float(r[2, 2]), 0.3)
            return rates, thrust_norm_for(model, max(0.0, thrust_n)), None
        if demand.kind is DemandKind.POSITION and demand.target_ned_m is not None:
            accel = gains.kp_per_s2 * (demand.target_ned_m - p) - gains.kd_per_s * vel
        else:  # descend
            accel = -gains.kd_per_s * vel
            if demand.target_ned_m is not None:
                accel[:2] += gains.kp_per_s2 * (demand.target_ned_m[:2] - p[:2])
            accel[2] = gains.kd_per_s * (demand.descent_m_s - vel[2])
        command = acceleration_to_rates(model, q, accel, demand.yaw_rad, gains)
        return command.rates_frd_rad_s, command.thrust_norm, command

    def fleet_truth(self) -> tuple[NDArray[np.uint8], FloatArray]:
        """Every vehicle's truth now, as sim/truth carries it: flags (B,) (bit 0 armed, bit 1
        landed) and state (B, 18): position, velocity, q, body rates, thrust, rotor speeds."""
        armed = np.array([v.endpoint.armed for v in self.vehicles], dtype=np.uint8)
        flags: NDArray[np.uint8] = (armed | (self._landed.astype(np.uint8) << 1)).astype(np.uint8)
        x = self._x
        state = np.concatenate((x[:, 0:13], total_thrust(self._x, self.params)[:, None], x[:, 13:17]), axis=1)
        return flags, state

    def truth(self, i: int) -> Truth:
        """The true state of vehicle i now."""
        x = self._x[i]
        return Truth(
            self.time_s,
            x[0:3].copy(),
            x[3:6].copy(),
            x[6:10].copy(),
            x[10:13].copy(),
            float(total_thrust(self._x, self.params)[i]),
            x[13:17].copy(),
            self.vehicles[i].endpoint.armed,
            bool(self._landed[i]),
        )
