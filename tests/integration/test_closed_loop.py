"""The control core flies the paper's figure-8 against the independent reference plant at 16 Hz."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.controller import Controller, FleetController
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
    """The default's disturbance observer, the position integral, and the law as printed (neither)."""
    believed = shipped_vehicle("iris")
    ref = FigureEight()
    start = ref.sample(0.0)
    truth = plant_for(believed, mass_scale=1.1)
    plant = ReferencePlant(truth, PlantState(start.position_ned_m.copy(), start.velocity_ned_m_s.copy()))
    tuning = {
        "observer": default_tuning(),
        "integral": replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0),
        "neither": replace(default_tuning(), disturbance_time_constant_s=0.0),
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


@pytest.mark.slow
def test_the_observer_learns_a_mass_error_as_a_thrust_scale_that_turns_with_the_thrust() -> None:
    """On the 4x figure-8 (3.8 m/s² sideways) a 10% mass error is 10% of every acceleration the
    thrust makes, not a fixed force: the observer's scale takes it (σ = 1/1.1 - 1), its additive
    part stays near zero, and the tracking holds."""
    believed = shipped_vehicle("iris")
    ref = FigureEight(speed=4.0)
    start = ref.sample(0.0)
    plant = ReferencePlant(
        plant_for(believed, mass_scale=1.1), PlantState(start.position_ned_m.copy(), start.velocity_ned_m_s.copy())
    )
    law = FleetController(believed, default_tuning(), 1)
    record = fly(Controller(believed, default_tuning(), law=law), plant, ref, 3 * ref.period_s)
    scale, additive = law.observer_scale[0], law.observer_additive_n[0]
    assert scale == pytest.approx(1 / 1.1 - 1, abs=0.01)
    assert np.linalg.norm(additive) < 0.02 * believed.hover_thrust_n
    # measured 23 mm after the first lap; 14.7 mm with no mass error, 63 mm with the position integral
    assert record.rms_error_m(after_s=ref.period_s) <= 0.03
