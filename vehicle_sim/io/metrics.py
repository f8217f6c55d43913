"""vehicle_sim's Prometheus endpoint (prometheus-client): per vehicle the endpoint's counters
(signing refusals included), each link direction's fates (delivered, lost, over the radio's rate),
armed, and how far the real-time loop has fallen behind.

As in the gateway, the event loop hands over an immutable snapshot (``publish``) and a scrape on
prometheus-client's thread only reads the newest one.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from vehicle_sim.sim import Simulation


@dataclass(frozen=True)
class VehicleSnapshot:
    """One simulated vehicle's figures at one instant."""

    name: str
    armed: bool
    endpoint: dict[str, int]
    uplink: dict[str, int]
    downlink: dict[str, int]


class SimMetrics(Collector):
    """A prometheus-client collector over the newest snapshot."""

    def __init__(self) -> None:
        self._vehicles: Sequence[VehicleSnapshot] = ()
        self._behind_s = 0.0
        self._behind_events = 0

    def publish(self, sim: Simulation, behind_s: float, behind_events: int) -> None:
        """Copy the figures (on the event loop)."""
        self._vehicles = tuple(
            VehicleSnapshot(
                v.spec.name,
                bool(v.endpoint.armed),
                dict(v.endpoint.counters),
                dict(v.uplink.counters),
                dict(v.downlink.counters),
            )
            for v in sim.vehicles
        )
        self._behind_s, self._behind_events = behind_s, behind_events

    def collect(self) -> Iterator[Metric]:
        """The metric families for one scrape."""
        behind = GaugeMetricFamily("mhg_sim_behind_realtime_seconds", "how late the real-time loop last woke")
        behind.add_metric([], self._behind_s)
        events = CounterMetricFamily(
            "mhg_sim_behind_realtime_events", "times the loop fell behind by more than the margin"
        )
        events.add_metric([], self._behind_events)
        yield from (behind, events)
        armed = GaugeMetricFamily("mhg_sim_armed", "the simulated autopilot is armed", labels=["vehicle"])
        endpoint = CounterMetricFamily(
            "mhg_sim_endpoint_events", "the PX4 endpoint's counters", labels=["vehicle", "event"]
        )
        link = CounterMetricFamily(
            "mhg_sim_link_frames", "the emulated radio's fates", labels=["vehicle", "direction", "fate"]
        )
        for v in self._vehicles:
            armed.add_metric([v.name], float(v.armed))
            for event, n in v.endpoint.items():
                endpoint.add_metric([v.name, event], n)
            for direction, counters in (("uplink", v.uplink), ("downlink", v.downlink)):
                for fate, n in counters.items():
                    link.add_metric([v.name, direction, fate], n)
        yield from (armed, endpoint, link)


def serve(metrics: Collector, host: str, port: int) -> None:
    """Serve ``metrics`` on http://host:port/metrics from prometheus-client's daemon thread."""
    registry = CollectorRegistry()
    registry.register(metrics)
    start_http_server(port, addr=host, registry=registry)
