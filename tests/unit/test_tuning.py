"""Load-time checks: the paper's printed tuning is refused where it is unstable, with a useful error."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle, shipped_vehicle_names
from gateway.control.errors import TuningRejected
from gateway.control.tuning import default_tuning, design, paper_tuning, preset
from gateway.control.vehicle import ThrustCurve, VehicleParams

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
    report = design(shipped_vehicle(name), default_tuning()).report
    assert report.spectral_radius < 0.9
    assert report.q_min_eigenvalue > 0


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
