"""References: analytic derivatives match finite differences; missions are continuous and preview across phases."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.control.trajectory import FigureEight, Reference, ReferencePoint, preview_many
from gateway.phases import Phase
from gateway.references import Circle, Hold, Mission, Quintic, Segment, goto_mission, paper_mission


def _check_derivatives(reference: object, times: np.ndarray, h: float = 1e-4) -> None:
    w = reference.preview(times)  # type: ignore[attr-defined]
    ahead = reference.preview(times + h)  # type: ignore[attr-defined]
    behind = reference.preview(times - h)  # type: ignore[attr-defined]
    for value, derivative in (
        ("position_ned_m", "velocity_ned_m_s"),
        ("velocity_ned_m_s", "acceleration_ned_m_s2"),
        ("acceleration_ned_m_s2", "jerk_ned_m_s3"),
    ):
        numeric = (getattr(ahead, value) - getattr(behind, value)) / (2 * h)
        np.testing.assert_allclose(getattr(w, derivative), numeric, atol=1e-5)


def test_quintic_derivatives_and_boundary_conditions() -> None:
    start = ReferencePoint(np.array([0.0, 1.0, -0.5]), np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.1, 0.0]))
    end = ReferencePoint(np.array([1.0, -1.0, -1.0]), np.array([0.0, 0.3, 0.0]))
    q = Quintic(2.0, 3.0, start, end)
    _check_derivatives(q, np.linspace(2.1, 4.9, 25))
    np.testing.assert_allclose(q.sample(2.0).velocity_ned_m_s, start.velocity_ned_m_s, atol=1e-12)
    np.testing.assert_allclose(q.sample(5.0).position_ned_m, end.position_ned_m, atol=1e-12)
    np.testing.assert_allclose(q.sample(6.0).position_ned_m, end.position_ned_m + end.velocity_ned_m_s, atol=1e-12)
    for t in (1.0, 2.0, 3.7, 5.0, 6.0):  # sample is its own path: it must be the preview's instant
        one, window = q.sample(t), q.preview(np.array([t])).point()
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2", "jerk_ned_m_s3"):
            np.testing.assert_allclose(getattr(one, name), getattr(window, name), atol=1e-12, err_msg=f"{name} at {t}")


def test_minimum_jerk_is_at_rest_at_both_ends() -> None:
    q = Quintic.rest_to_rest(0.0, 2.0, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    for t in (0.0, 2.0):
        sample = q.sample(t)
        assert np.allclose(sample.velocity_ned_m_s, 0.0) and np.allclose(sample.acceleration_ned_m_s2, 0.0)
    assert q.sample(1.0).position_ned_m[0] == pytest.approx(0.5)


def test_circle_derivatives() -> None:
    _check_derivatives(Circle(1.0, np.array([0.0, 0.0, -1.0]), 0.7, 0.9), np.linspace(0.0, 10.0, 31))


@pytest.mark.parametrize("step_test", [True, False])
def test_paper_mission_is_continuous_up_to_acceleration_and_previews_across_phases(step_test: bool) -> None:
    mission = paper_mission(10.0, np.array([0.0, 0.0, 0.0]), step_test=step_test)
    names = [s.name for s in mission.segments]
    assert names[:2] == ["takeoff", "hover"] and "figure8" in names and names[-2:] == ["land", "touchdown"]
    assert (Phase.STEP in names) == step_test == (Phase.HOLD_STEP in names)
    full = paper_mission(10.0, np.array([0.0, 0.0, 0.0]))
    assert full.end_s - mission.end_s == pytest.approx(0.0 if step_test else 5.0)
    for a, b in zip(mission.segments, mission.segments[1:], strict=False):
        left, right = a.reference.sample(a.end_s), b.reference.sample(b.start_s)
        np.testing.assert_allclose(left.position_ned_m, right.position_ned_m, atol=1e-9, err_msg=f"{a.name}->{b.name}")
        np.testing.assert_allclose(
            left.velocity_ned_m_s, right.velocity_ned_m_s, atol=1e-9, err_msg=f"{a.name}->{b.name}"
        )
        np.testing.assert_allclose(
            left.acceleration_ned_m_s2, right.acceleration_ned_m_s2, atol=1e-9, err_msg=f"{a.name}->{b.name}"
        )
    boundary = mission.segments[0].end_s
    window = mission.preview(np.array([boundary - 0.1, boundary + 0.1]))
    np.testing.assert_allclose(
        window.position_ned_m[1], mission.segments[1].reference.sample(boundary + 0.1).position_ned_m
    )
    assert mission.end_s - 10.0 < 90.0  # the demo's flight fits in well under three minutes


def test_missions_refuse_gaps() -> None:
    hold = Hold(np.zeros(3))
    with pytest.raises(ValueError, match="starts at"):
        Mission((Segment(Phase.HOVER, 0.0, 1.0, hold), Segment(Phase.HOLD, 2.0, 3.0, hold)))


def test_a_fleets_preview_is_each_references_own_kind_by_kind() -> None:
    """preview_many batches the kinds that offer preview_rows (and a mission's covering segment);
    every row must equal that reference's own preview, across segment boundaries too."""
    rng = np.random.default_rng(5)
    mission = paper_mission(0.0, np.array([0.5, -0.2, 0.0]), laps=1)
    references: list[Reference] = []
    starts: list[float] = []
    for i in range(40):
        kind = i % 7
        if kind == 0:
            references.append(mission)
            starts.append(float(rng.choice([1.0, 3.8, 6.9, 12.0, 40.0, 60.0, 200.0])))  # 3.8, 6.9: boundaries
        elif kind == 1:
            references.append(Hold(rng.normal(size=3), float(rng.normal())))
            starts.append(float(rng.uniform(0, 10)))
        elif kind == 2:
            start = ReferencePoint(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), yaw_rad=0.2)
            end = ReferencePoint(rng.normal(size=3), rng.normal(size=3), yaw_rad=-0.4)
            references.append(Quintic(2.0, 3.0, start, end))
            starts.append(float(rng.choice([0.0, 1.8, 3.0, 4.7, 8.0])))  # before, across, inside, after
        elif kind == 3:
            references.append(FigureEight(t0_s=float(rng.uniform(0, 5)), speed=float(rng.uniform(0.5, 4)), yaw_rad=0.3))
            starts.append(float(rng.uniform(0, 30)))
        elif kind == 4:
            references.append(Circle(1.0, rng.normal(size=3), 0.7, 0.9))  # no batched form: row by row
            starts.append(float(rng.uniform(0, 10)))
        elif kind == 5:
            references.append(ReferencePoint(rng.normal(size=3), rng.normal(size=3), yaw_rad=1.0, yaw_rate_rad_s=0.1))
            starts.append(0.0)
        else:
            references.append(goto_mission(1.0, np.zeros(3), np.array([1.0, 0.0, -1.0]), 0.5, 0.0))
            starts.append(float(rng.uniform(0, 6)))
    times = np.array(starts)[:, None] + np.arange(12) * 0.0625
    batch = preview_many(references, times)
    for i, reference in enumerate(references):
        own = reference.preview(times[i])
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2", "jerk_ned_m_s3"):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(own, name), atol=1e-12, err_msg=f"{i} {name}")
        np.testing.assert_allclose(batch.yaw_rad[i], own.yaw_rad, atol=1e-15)
        np.testing.assert_allclose(batch.yaw_rate_rad_s[i], own.yaw_rate_rad_s, atol=1e-15)


def test_a_fleet_of_missions_across_their_segments_is_batched_piece_by_piece() -> None:
    """Every row a mission, most windows across a segment boundary (take-off to hover, hover to
    lead-in, lead-in to the figure-8) and one inside: each row's instants come from their own
    segment, as the mission's own preview gives them, through the pieces' kinds batched."""
    missions = [paper_mission(0.1 * i, np.array([0.5 * i, 0.0, 0.0]), laps=1, step_test=False) for i in range(6)]
    starts = np.array([3.7, 6.6, 10.5, 3.9, 20.0, 6.95]) + 0.1 * np.arange(6)
    times = starts[:, None] + np.arange(12) * 0.0625
    assert sum(len(m.pieces(t)) > 1 for m, t in zip(missions, times, strict=True)) == 5
    batch = preview_many(missions, times)
    for i, mission in enumerate(missions):
        own = mission.preview(times[i])
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2", "jerk_ned_m_s3"):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(own, name), atol=1e-12, err_msg=f"{i} {name}")
        np.testing.assert_array_equal(batch.yaw_rad[i], own.yaw_rad)
        np.testing.assert_array_equal(batch.yaw_rate_rad_s[i], own.yaw_rate_rad_s)


def test_figure_eight_sample_is_the_preview_instant() -> None:
    eight = FigureEight(t0_s=1.3, speed=4.0, center_ned_m=np.array([0.5, -2.0, -1.0]), yaw_rad=0.4)
    for t in (0.0, 1.3, 2.71, 9.9, 40.0):  # sample is its own path (floats): it must be the preview's instant
        one, window = eight.sample(t), eight.preview(np.array([t])).point()
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2", "jerk_ned_m_s3"):
            np.testing.assert_allclose(getattr(one, name), getattr(window, name), atol=1e-12, err_msg=f"{name} at {t}")
        assert (one.yaw_rad, one.yaw_rate_rad_s) == (window.yaw_rad, window.yaw_rate_rad_s)
