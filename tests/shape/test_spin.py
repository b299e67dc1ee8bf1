"""Spin from orientations: rate and axis recovered, with uncertainties that cover the truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fragtrack.errors import GeometryError, InputError
from fragtrack.shape.rotating.spin import estimate_spin

FPS = 12_500.0


def _spinning(
    rng: np.random.Generator, rate: float, frames: int, noise_deg: float, step: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = np.arange(0, frames, step) / FPS
    start = Rotation.random(random_state=rng)
    truth = Rotation.from_rotvec(np.outer(t, rate * axis)) * start
    noise = Rotation.from_rotvec(rng.normal(scale=np.radians(noise_deg), size=(len(t), 3)))
    return (noise * truth).as_matrix(), t, axis


def test_many_turns_are_unwrapped() -> None:
    rng = np.random.default_rng(0)
    rotations, t, axis = _spinning(rng, 1000.0, 400, 0.0)  # 5 turns, 0.08 rad a frame
    spin = estimate_spin(rotations, t)
    assert spin.rate_rad_s == pytest.approx(1000.0, rel=1e-9)
    assert np.allclose(spin.axis, axis, atol=1e-9)
    assert spin.frames == len(t)


def test_uncertainties_cover_the_truth() -> None:
    rng = np.random.default_rng(1)
    rate_z, axis_deg = [], []
    for _ in range(300):
        rate = rng.uniform(100.0, 600.0)
        rotations, t, axis = _spinning(rng, rate, int(rng.integers(60, 300)), 0.3, step=3)
        spin = estimate_spin(rotations, t)
        rate_z.append(abs(spin.rate_rad_s - rate) / spin.rate_sigma_rad_s)
        angle = np.degrees(np.arccos(np.clip(spin.axis @ axis, -1.0, 1.0)))
        axis_deg.append(angle / spin.axis_sigma_deg)
    # Gaussian: 95.4 % within 2σ; 300 draws give ±1.2 % of sampling spread
    assert 0.92 <= np.mean(np.array(rate_z) <= 2.0) <= 0.985
    # the angle is a 2-D error's length (Rayleigh with σ per direction = axis_sigma/√2):
    # P(angle ≤ axis_sigma) = 1 − e^(−1) = 0.63
    assert 0.56 <= np.mean(np.array(axis_deg) <= 1.0) <= 0.70


def test_orientations_too_far_apart_are_refused() -> None:
    rng = np.random.default_rng(2)
    rotations, t, _ = _spinning(rng, 1000.0, 400, 0.0, step=40)  # 3.2 rad between views
    with pytest.raises(GeometryError, match="unwrapped"):
        estimate_spin(rotations, t)


def test_bad_shapes_and_times() -> None:
    rotations = np.repeat(np.eye(3)[None], 4, axis=0)
    with pytest.raises(InputError, match="increasing"):
        estimate_spin(rotations, np.array([0.0, 1.0, 1.0, 2.0]))
    with pytest.raises(InputError, match="shapes"):
        estimate_spin(rotations[:, :2], np.arange(4.0))
