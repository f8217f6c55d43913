"""The gateway's Prometheus endpoint (prometheus-client): per vehicle state, ticks, setpoints,
latency, mocap rejections by reason, link and signing counters; for the process, the garbage
collector's collections and pauses (mhg_common/gc_pauses.py).

The event loop owns every core; prometheus-client serves scrapes from its own thread. So the loop
hands over immutable snapshots (``publish`` once, then ``update`` per vehicle as its status goes
out, and ``update_gc``) and a scrape only reads the newest ones: no lock, no counter read while
the loop changes it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily, Metric
from prometheus_client.registry import Collector

from gateway.core import GatewayCore
from gateway.latency import LatencyHistogram
from gateway.supervisor import State

LATENCY_EDGES_S = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05)


@dataclass(frozen=True)
class VehicleSnapshot:
    """One vehicle's figures at one instant (plain values, safe to read from another thread)."""

    name: str
    state: str
    connected: bool
    armed: bool
    gateway: dict[str, int]
    mocap: dict[str, int]
    link: dict[str, int]
    latency_buckets: list[int]
    latency_count: int
    latency_sum_s: float
    owned: bool = True
    """Whether this gateway owns the vehicle (a standby's is 0: docs/scale-out.md)."""


def snapshot(name: str, core: GatewayCore, latency: LatencyHistogram, latency_sum_s: float) -> VehicleSnapshot:
    """Copy what the metrics show from a core (on the event loop)."""
    return VehicleSnapshot(
        name,
        core.supervisor.state.value,
        core.session.connected,
        core.session.armed,
        dict(core.counters),
        dict(core.ingest.counters),
        dict(core.session.counters),
        latency.cumulative(LATENCY_EDGES_S),
        latency.count,
        latency_sum_s,
        core.flies,
    )


class GatewayMetrics(Collector):
    """A prometheus-client collector over the newest snapshot."""

    def __init__(self) -> None:
        self._vehicles: Sequence[VehicleSnapshot] = ()
        self._joined = False
        self._gc: dict[str, Any] | None = None

    def publish(self, vehicles: Sequence[VehicleSnapshot], joined: bool, gc: dict[str, Any]) -> None:
        """Replace the snapshot (each a reference assignment: atomic for the scraping thread);
        ``gc`` is ``GcPauses.to_json()``, a copy."""
        self._vehicles, self._joined, self._gc = tuple(vehicles), joined, gc

    def update(self, index: int, vehicle: VehicleSnapshot) -> None:
        """Replace vehicle ``index``'s snapshot alone (the daemon refreshes them a slice at a time,
        gateway/staggered.py); a scrape sees the old tuple or the new one, whole."""
        vehicles = list(self._vehicles)
        vehicles[index] = vehicle
        self._vehicles = tuple(vehicles)

    def update_gc(self, gc: dict[str, Any]) -> None:
        """Replace the garbage collector's figures (``GcPauses.to_json()``, a copy)."""
        self._gc = gc

    def collect(self) -> Iterator[Metric]:
        """The metric families for one scrape."""
        vehicles, gc = self._vehicles, self._gc
        joined = GaugeMetricFamily("mhg_gateway_zenoh_joined", "1 once the gateway has joined Zenoh")
        joined.add_metric([], 1.0 if self._joined else 0.0)
        yield joined
        if gc is not None:
            yield from _gc_families(gc)
        state = GaugeMetricFamily(
            "mhg_gateway_state", "1 for the supervisor's present state", labels=["vehicle", "state"]
        )
        connected = GaugeMetricFamily(
            "mhg_gateway_vehicle_connected", "the vehicle's MAVLink is alive", labels=["vehicle"]
        )
        armed = GaugeMetricFamily(
            "mhg_gateway_vehicle_armed", "armed, from the vehicle's heartbeat", labels=["vehicle"]
        )
        owned = GaugeMetricFamily(
            "mhg_gateway_vehicle_owned", "1 while this gateway owns the vehicle (docs/scale-out.md)", labels=["vehicle"]
        )
        ticks = CounterMetricFamily("mhg_gateway_ticks", "control ticks run", labels=["vehicle"])
        sent = CounterMetricFamily("mhg_gateway_setpoints_sent", "SET_ATTITUDE_TARGET frames sent", labels=["vehicle"])
        mocap = CounterMetricFamily(
            "mhg_gateway_mocap_samples", "pose samples by ingest outcome", labels=["vehicle", "outcome"]
        )
        link = CounterMetricFamily(
            "mhg_gateway_link_events",
            "MAVLink session counters (signing refusals included)",
            labels=["vehicle", "event"],
        )
        events = CounterMetricFamily(
            "mhg_gateway_events", "gateway counters (commands refused, faults, states)", labels=["vehicle", "event"]
        )
        latency = HistogramMetricFamily(
            "mhg_gateway_pose_to_setpoint_latency_seconds", "capture to socket", labels=["vehicle"]
        )
        for v in vehicles:
            for s in State:
                state.add_metric([v.name, s.value], 1.0 if s.value == v.state else 0.0)
            connected.add_metric([v.name], float(v.connected))
            armed.add_metric([v.name], float(v.armed))
            owned.add_metric([v.name], float(v.owned))
            ticks.add_metric([v.name], v.gateway.get("ticks", 0))
            sent.add_metric([v.name], v.link.get("setpoints_sent", 0))
            for outcome, n in v.mocap.items():
                mocap.add_metric([v.name, outcome], n)
            for event, n in v.link.items():
                link.add_metric([v.name, event], n)
            for event, n in v.gateway.items():
                events.add_metric([v.name, event], n)
            buckets = [(f"{edge:g}", n) for edge, n in zip(LATENCY_EDGES_S, v.latency_buckets, strict=True)]
            latency.add_metric([v.name], [*buckets, ("+Inf", v.latency_count)], v.latency_sum_s)
        yield from (state, connected, armed, owned, ticks, sent, mocap, link, events, latency)


def _gc_families(gc: dict[str, Any]) -> Iterator[Metric]:
    collections = CounterMetricFamily(
        "mhg_gateway_gc_collections", "garbage collections while flying", labels=["generation"]
    )
    seconds = CounterMetricFamily(
        "mhg_gateway_gc_pause_seconds", "time the event loop stood in garbage collections", labels=["generation"]
    )
    for generation, (n, s) in enumerate(zip(gc["collections"], gc["seconds"], strict=True)):
        collections.add_metric([str(generation)], n)
        seconds.add_metric([str(generation)], s)
    longest = GaugeMetricFamily("mhg_gateway_gc_longest_pause_seconds", "the longest garbage collection while flying")
    longest.add_metric([], gc["longest_s"])
    yield from (collections, seconds, longest)


def serve(metrics: Collector, host: str, port: int) -> None:
    """Serve ``metrics`` on http://host:port/metrics from prometheus-client's daemon thread."""
    registry = CollectorRegistry()
    registry.register(metrics)
    start_http_server(port, addr=host, registry=registry)
