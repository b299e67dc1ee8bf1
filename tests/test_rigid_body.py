"""Torque-free rotation: the symmetric top's closed form, conserved momentum and energy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fragtrack.errors import InputError
from fragtrack.rigid_body import torque_free_motion


def _body_rates(rotations: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    return np.einsum("nji,nj->ni", rotations, omegas)


def test_symmetric_top_precesses_at_the_closed_form_rate() -> None:
    # I1 = I2 = 1, I3 = 1.8 (a disc): w precesses about the body's z at Ω = (I3 − I1) / I1 · w3
    times = np.linspace(-0.02, 0.02, 201)
    rotations, omegas = torque_free_motion(
        np.array([40.0, 0.0, 250.0]), np.diag([1.0, 1.0, 1.8]), times
    )
    rate = 0.8 * 250.0
    expected = np.column_stack(
        [40.0 * np.cos(rate * times), 40.0 * np.sin(rate * times), np.full_like(times, 250.0)]
    )
    assert np.abs(_body_rates(rotations, omegas) - expected).max() < 1e-6


def test_momentum_and_energy_are_conserved_and_rotations_are_orthonormal() -> None:
    axes = Rotation.from_rotvec([0.3, -0.7, 0.2]).as_matrix()
    inertia = axes @ np.diag([1.0, 2.1, 2.9]) @ axes.T  # principal axes off the object frame
    start = Rotation.from_rotvec([1.0, 0.5, -2.0]).as_matrix()
    times = np.array([0.03, -0.01, 0.0, 0.012, -0.025])  # unordered, both signs
    rotations, omegas = torque_free_motion(np.array([120.0, -300.0, 80.0]), inertia, times, start)
    assert rotations.shape == (5, 3, 3) and omegas.shape == (5, 3)
    assert np.allclose(rotations[2], start) and np.allclose(omegas[2], [120.0, -300.0, 80.0])
    assert np.allclose(np.einsum("nij,nkj->nik", rotations, rotations), np.eye(3), atol=1e-12)
    momentum = np.einsum("nij,jk,nlk,nl->ni", rotations, inertia, rotations, omegas)
    assert np.abs(momentum - momentum[2]).max() < 1e-7 * np.linalg.norm(momentum[2])
    body = _body_rates(rotations, omegas)
    energy = np.einsum("ni,ij,nj->n", body, inertia, body)
    assert np.ptp(energy) < 1e-9 * energy.mean()
    assert np.ptp(np.linalg.norm(omegas, axis=1)) > 10.0  # |ω| itself is not conserved


def test_time_reversal_returns_to_the_start() -> None:
    inertia = np.diag([1.0, 1.7, 2.4])
    rotations, omegas = torque_free_motion(np.array([90.0, 200.0, -60.0]), inertia, [0.02])
    back, _ = torque_free_motion(omegas[0], inertia, [-0.02], rotations[0])
    assert np.allclose(back[0], np.eye(3), atol=1e-9)


@pytest.mark.parametrize(
    "inertia",
    [
        np.diag([1.0, 1.0, 3.0]),
        np.diag([1.0, -1.0, 1.0]),
        np.eye(2),
        [[1, 2, 0], [0, 1, 0], [0, 0, 1]],
    ],
)
def test_impossible_inertia_is_named(inertia) -> None:
    with pytest.raises(InputError, match="inertia"):
        torque_free_motion(np.array([1.0, 0.0, 0.0]), np.asarray(inertia, float), [0.01])
