"""Load-time checks: the paper's printed tuning is refused where it is unstable, with a useful error."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle, shipped_vehicle_names
from gateway.control.controller import Controller
from gateway.control.errors import TuningRejected
from gateway.control.trajectory import ReferencePoint
from gateway.control.tuning import default_tuning, design, paper_tuning, preset
from gateway.control.vehicle import ThrustCurve, VehicleParams
from tests.support.closed_loop import fly, plant_for
from tests.support.plant import PlantState, ReferencePlant

G = 9.80665


def _vehicle(mass: float) -> VehicleParams:
    return VehicleParams(f"{mass} kg", mass, 0.01, ThrustCurve(3.0 * mass * G, 1.0))


def test_paper_q_is_indefinite() -> None:
    assert np.linalg.eigvalsh(paper_tuning().q)[0] < 0


def test_paper_preset_accepted_for_a_30_gram_vehicle() -> None:
    report = design(_vehicle(0.03), paper_tuning()).report
    assert report.spectral_radius < 1.0
    assert report.q_min_eigenvalue < 0


def test_paper_preset_refused_for_a_half_kilogram_vehicle_with_the_reason() -> None:
    with pytest.raises(TuningRejected) as err:
        design(_vehicle(0.5), paper_tuning())
    assert err.value.check == "nominal closed loop stable"
    assert "spectral radius 1.0" in err.value.detail
    assert "m = 0.5 kg" in err.value.detail
    assert "weights_per_unit_mass" in err.value.advice


def test_paper_preset_stability_boundary_is_near_0_15_kg() -> None:
    """The docs say the printed tuning is unstable above roughly 0.15 kg at 16 Hz, N = 5."""
    design(_vehicle(0.12), paper_tuning())
    with pytest.raises(TuningRejected):
        design(_vehicle(0.2), paper_tuning())


@pytest.mark.parametrize("name", shipped_vehicle_names())
def test_default_is_stable_with_margin_for_every_shipped_vehicle(name: str) -> None:
    """The MPC's loop with margin; with the default's slow position integral in it, still stable."""
    alone = design(shipped_vehicle(name), replace(default_tuning(), position_integral_per_s2=0.0)).report
    assert alone.spectral_radius < 0.9
    assert alone.q_min_eigenvalue > 0
    assert design(shipped_vehicle(name), default_tuning()).report.spectral_radius < 0.99


def test_asymmetric_q_is_refused() -> None:
    q = default_tuning().q.copy()
    q[0, 3] = 1.0
    with pytest.raises(TuningRejected, match="Q symmetric"):
        design(_vehicle(0.5), replace(default_tuning(), q=q))


def test_asymmetric_p_is_refused() -> None:
    p = np.eye(3)
    p[0, 1] = 0.5
    with pytest.raises(TuningRejected, match="P symmetric"):
        design(_vehicle(0.5), replace(default_tuning(), p=p))


def test_cost_without_minimum_is_refused() -> None:
    with pytest.raises(TuningRejected, match="H positive definite") as err:
        design(_vehicle(0.5), replace(default_tuning(), p=-np.eye(3)))
    assert "smallest eigenvalue" in err.value.detail


def test_non_finite_weights_are_refused() -> None:
    q = default_tuning().q.copy()
    q[2, 2] = np.nan
    with pytest.raises(TuningRejected, match="Q finite"):
        design(_vehicle(0.5), replace(default_tuning(), q=q))


def test_presets_by_name() -> None:
    assert preset("paper").horizon == 5
    with pytest.raises(KeyError, match="known"):
        preset("aggressive")


def test_the_stability_check_covers_the_offset_free_parts_switched_on() -> None:
    """The observer and the integral are states of the loop the check measures: the integral's
    slow pole shows (the issue measured 0.985), a too greedy integral is refused, and so is a
    negative gain."""
    iris = shipped_vehicle("iris")
    bare = replace(default_tuning(), disturbance_time_constant_s=0.0)
    assert design(iris, bare).report.spectral_radius == pytest.approx(0.785, abs=1e-3)
    assert design(iris, default_tuning()).report.spectral_radius == pytest.approx(0.814, abs=1e-3)  # the observer
    integral = replace(bare, position_integral_per_s2=2.0)
    assert design(iris, integral).report.spectral_radius == pytest.approx(0.986, abs=1e-3)
    with pytest.raises(TuningRejected, match=r"spectral radius 1\.00.*position_integral_per_s2"):
        design(iris, replace(bare, position_integral_per_s2=50.0))
    with pytest.raises(TuningRejected, match="offset-free gains"):
        design(iris, replace(bare, disturbance_time_constant_s=-0.1))


def test_the_augmented_loop_predicts_the_integral_that_diverges() -> None:
    """The check's verdict holds on the reference plant (a nonlinear rigid body, true state): an
    integral it calls unstable (ρ >= 1 at 55 per s²) diverges from a 5 cm offset, one it accepts
    (2.0, ρ = 0.986) settles."""
    iris = shipped_vehicle("iris")
    truth = plant_for(iris)
    point = ReferencePoint(np.array([0.0, 0.0, -1.0]))
    for gain, settles in ((2.0, True), (55.0, False)):
        tuning = replace(
            default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=gain, max_spectral_radius=10.0
        )
        rho = design(iris, tuning).report.spectral_radius
        assert (rho < 1.0) == settles
        plant = ReferencePlant(truth, PlantState(np.array([0.05, 0.0, -1.0]), np.zeros(3)))
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging plant overflows on its way out
                record = fly(Controller(iris, tuning), plant, point, 20.0)
            settled = record.max_error_m(after_s=15.0) < 0.01
        except ValueError:  # the state ran off to infinity: the estimate is no longer finite
            settled = False
        assert settled == settles, (gain, rho)
