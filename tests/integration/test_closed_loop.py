"""The control core flies the paper's figure-8 against the independent reference plant at 16 Hz."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gateway.config import shipped_vehicle
from gateway.control.controller import Controller
from gateway.control.trajectory import FigureEight
from gateway.control.tuning import default_tuning, paper_tuning
from gateway.control.vehicle import VehicleParams
from tests.support.closed_loop import FlightRecord, fly, plant_for
from tests.support.plant import PlantState, ReferencePlant


def _fly(vehicle: VehicleParams, drop_fraction: float, laps: float = 2.0, paper: bool = False) -> FlightRecord:
    ref = FigureEight()
    start = ref.sample(0.0)
    truth = plant_for(vehicle)
    plant = ReferencePlant(truth, PlantState(start.position_ned_m.copy(), start.velocity_ned_m_s.copy()))
    ctl = Controller(vehicle, paper_tuning() if paper else default_tuning())
    return fly(ctl, plant, ref, laps * ref.period_s, drop_fraction=drop_fraction, seed=4)


@pytest.mark.slow
def test_figure_eight_at_16_hz_tracks_within_5_mm_rms() -> None:
    record = _fly(shipped_vehicle("iris"), drop_fraction=0.0)
    assert record.rms_error_m() <= 0.005
    assert record.singular == 0


@pytest.mark.slow
def test_figure_eight_stays_bounded_with_a_fifth_of_setpoints_dropped() -> None:
    record = _fly(shipped_vehicle("hummingbird"), drop_fraction=0.2)
    assert 0.15 < record.dropped / (record.sent + record.dropped) < 0.25
    assert record.max_error_m() <= 0.05
    assert record.rms_error_m() <= 0.01


@pytest.mark.slow
def test_paper_preset_flies_the_30_gram_vehicle() -> None:
    record = _fly(shipped_vehicle("crazyflie"), drop_fraction=0.0, laps=1.0, paper=True)
    assert record.rms_error_m() <= 0.03


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["observer", "integral", "neither"])
def test_the_disturbance_observer_or_the_integral_removes_the_offset_of_a_ten_percent_mass_error(
    variant: str,
) -> None:
    """The disturbance observer, the default's position integral, and the law as printed (neither)."""
    believed = shipped_vehicle("iris")
    ref = FigureEight()
    start = ref.sample(0.0)
    truth = plant_for(believed, mass_scale=1.1)
    plant = ReferencePlant(truth, PlantState(start.position_ned_m.copy(), start.velocity_ned_m_s.copy()))
    tuning = {
        "observer": replace(default_tuning(), disturbance_time_constant_s=0.3, position_integral_per_s2=0.0),
        "integral": default_tuning(),
        "neither": replace(default_tuning(), position_integral_per_s2=0.0),
    }[variant]
    record = fly(Controller(believed, tuning), plant, ref, 2 * ref.period_s)
    after_lap = record.rms_error_m(after_s=ref.period_s)
    if variant == "observer":
        assert after_lap <= 0.002  # measured ~1 mm
        assert record.rms_error_m(after_s=5.0) <= 0.002  # settled within 5 s of engaging
    elif variant == "integral":
        assert after_lap <= 0.005  # measured ~4 mm
        assert record.rms_error_m(after_s=5.0) > 0.005  # ~10 mm: a time constant of about 4 s
    else:
        assert after_lap > 0.05  # the printed law sags ~11 cm
