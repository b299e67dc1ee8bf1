"""Ballistic motion: gravity along +Y of the rig, constant spin, no collisions."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.errors import GeometryError, InputError
from fragtrack.synth.motion import SPIN_RANGES_RAD_S, plan_trajectories
from fragtrack.synth.rig import GRAVITY_RIG_MM_S2, make_rig, working_point

FPS = 12_500.0
FRAMES = 500
DURATION = FRAMES / FPS


INERTIA = np.array([[1.0, 0.1, 0.0], [0.1, 2.2, 0.3], [0.0, 0.3, 2.9]])
"""An asymmetric body's inertia, its principal axes off the object frame's."""


def _plan(scenario: str, radii: list[float], seed: int = 3) -> list:
    rng = np.random.default_rng(seed)
    rig = make_rig(np.random.default_rng(seed + 100))
    return plan_trajectories(
        rng,
        rig,
        radii,
        scenario=scenario,
        duration_s=DURATION,
        working_point_mm=working_point(300.0),
        inertias=[INERTIA * r * r for r in radii],
    )


def test_gravity_is_plus_y_of_the_rig() -> None:
    assert np.allclose(GRAVITY_RIG_MM_S2, [0.0, 9810.0, 0.0])


def test_fitted_acceleration_is_g() -> None:
    times = np.arange(FRAMES) / FPS
    for trajectory in _plan("clean", [5.0, 8.0, 12.0]):
        positions = trajectory.position(times)
        # least-squares parabola per axis; exact data, so the fit is exact to rounding
        coefficients = np.polyfit(times, positions, 2)
        acceleration = 2.0 * coefficients[0]
        assert np.allclose(acceleration, GRAVITY_RIG_MM_S2, atol=1e-3)  # mm/s², of 9810
        # the velocity is the derivative of the position (central differences are exact)
        velocity = trajectory.velocity(times[1:-1])
        central = (positions[2:] - positions[:-2]) / (2.0 / FPS)
        assert np.allclose(velocity, central, atol=1e-6)


def test_speeds_and_spins_in_range() -> None:
    for scenario, (low, high) in SPIN_RANGES_RAD_S.items():
        for trajectory in _plan(scenario, [4.0, 6.0, 8.0, 10.0]):
            speeds = np.linalg.norm(trajectory.velocity(np.linspace(0, DURATION, 50)), axis=1)
            # drawn at the crossing time in 0.5–5 m/s; gravity adds at most g·T = 0.39 m/s
            assert np.all(speeds > 500.0 - 9810.0 * DURATION)
            assert np.all(speeds < 5000.0 + 9810.0 * DURATION)
            assert low <= trajectory.spin_rad_s <= high


def test_rotation_turns_at_the_spin_rate() -> None:
    trajectory = _plan("rotating", [8.0])[0]
    dt = 1.0 / FPS
    r0, r1 = trajectory.rotation(0.1 * DURATION), trajectory.rotation(0.1 * DURATION + dt)
    angle = np.arccos(np.clip((np.trace(r1 @ r0.T) - 1.0) / 2.0, -1.0, 1.0))
    assert angle / dt == pytest.approx(trajectory.spin_rad_s, rel=1e-6)
    assert 100.0 <= trajectory.spin_rad_s <= 300.0
    assert np.allclose(trajectory.rotation(0.3) @ trajectory.rotation(0.3).T, np.eye(3))


def test_tumbling_keeps_the_angular_momentum_not_omega() -> None:
    trajectory = _plan("tumbling", [8.0])[0]
    times = np.linspace(0.0, DURATION, 101)
    rotations = trajectory.rotations(times)
    omegas = trajectory.omegas(times)
    inertia = trajectory.inertia
    momentum = np.einsum("nij,jk,nlk,nl->ni", rotations, inertia, rotations, omegas)
    assert np.allclose(momentum, momentum[0], rtol=0, atol=1e-8 * np.linalg.norm(momentum[0]))
    turn = np.degrees(np.arccos(omegas @ omegas[0] / np.linalg.norm(omegas, axis=1) ** 2))
    assert turn.max() > 5.0  # ω wanders: not a steady spin
    assert trajectory.spin_rad_s == pytest.approx(np.linalg.norm(omegas[0]))
    # the angular velocity is the derivative of the orientation
    dt = 1e-7
    step = trajectory.rotation(0.3 * DURATION + dt) @ trajectory.rotation(0.3 * DURATION).T
    rate = np.array([step[2, 1], step[0, 2], step[1, 0]]) / dt
    assert rate == pytest.approx(trajectory.omegas(np.array([0.3 * DURATION]))[0], rel=1e-4)


def test_tumbling_needs_the_inertias() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="inertias"):
        plan_trajectories(
            rng,
            make_rig(rng),
            [8.0],
            scenario="tumbling",
            duration_s=DURATION,
            working_point_mm=working_point(300.0),
        )


def test_no_two_fragments_collide() -> None:
    radii = [10.0, 12.0, 8.0, 15.0, 9.0, 11.0]
    for scenario in ("clean", "overlap"):
        planned = _plan(scenario, radii)
        times = np.linspace(0.0, DURATION, 2001)
        for i in range(len(planned)):
            for j in range(i + 1, len(planned)):
                gap = np.linalg.norm(
                    planned[i].position(times) - planned[j].position(times), axis=1
                ).min()
                assert gap > radii[i] + radii[j]


def test_overlap_pairs_cross_a_line_of_sight() -> None:
    rig = make_rig(np.random.default_rng(103))
    planned = _plan("overlap", [10.0, 10.0, 10.0, 10.0])
    times = np.linspace(0.0, DURATION, 2001)
    for pair, camera in ((0, rig.cameras[0]), (2, rig.cameras[1])):
        a, b = planned[pair].position(times), planned[pair + 1].position(times)
        # angle between the two centres seen from the camera, against their angular radii
        da = a - camera.center_rig_mm
        db = b - camera.center_rig_mm
        cosine = np.einsum("ij,ij->i", da, db) / (
            np.linalg.norm(da, axis=1) * np.linalg.norm(db, axis=1)
        )
        separation = np.arccos(np.clip(cosine, -1, 1)).min()
        assert separation < 10.0 / np.linalg.norm(da, axis=1).max()


def test_fragments_pass_the_working_volume() -> None:
    times = np.linspace(0.0, DURATION, 501)
    centre = working_point(300.0)
    for trajectory in _plan("clean", [5.0] * 5):
        distance = np.abs(trajectory.position(times) - centre).max(axis=1).min()
        assert distance <= 35.0 + 1e-9


def test_clean_arguments_are_checked() -> None:
    rng = np.random.default_rng(0)
    rig = make_rig(np.random.default_rng(1))
    common = {"scenario": "clean", "duration_s": DURATION, "working_point_mm": working_point(300.0)}
    with pytest.raises(InputError, match="hull_vertices_mm"):
        plan_trajectories(rng, rig, [5.0, 6.0], hull_vertices_mm=[np.eye(3)], **common)
    with pytest.raises(InputError, match="gap_px"):
        plan_trajectories(rng, rig, [5.0], gap_px=-1.0, **common)
    with pytest.raises(InputError, match="frames"):
        plan_trajectories(rng, rig, [5.0], frames=0, **common)


def test_clean_gives_up_when_nothing_fits() -> None:
    rng = np.random.default_rng(0)
    rig = make_rig(np.random.default_rng(1))
    with pytest.raises(GeometryError, match="could not place"):
        # five balls of 60 mm radius: each fills the 120 mm field
        plan_trajectories(
            rng,
            rig,
            [60.0] * 5,
            scenario="clean",
            duration_s=DURATION,
            working_point_mm=working_point(300.0),
        )
