"""Spin from the period of the silhouettes: found where they repeat, never where they do not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fragtrack.errors import InputError
from fragtrack.shape.rotating.period import period_columns, silhouette_period
from fragtrack.shape.silhouette import silhouette_contour
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shapes import random_shape

FPS = 12_500.0


def _scene(seed: int, rate_rad_s: float, frames: int) -> tuple[dict, dict, dict]:
    """Exact silhouettes of a cell or rock spinning about a random fixed axis while it flies
    across the working point of a small, deliberately unequal rig."""
    rng = np.random.default_rng(seed)
    cameras = {camera.camera_id: camera for camera in make_rig(rng, size_px=192).cameras}
    shape = random_shape(rng, (3000.0, 8000.0))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    start = Rotation.random(random_state=rng)
    velocity = rng.normal(size=3)
    velocity *= 2000.0 / np.linalg.norm(velocity)
    contours, positions = {}, {}
    for frame in range(frames):
        t = (frame - frames / 2) / FPS
        rotation = (Rotation.from_rotvec(rate_rad_s * t * axis) * start).as_matrix()
        position = working_point(300.0) + velocity * t + np.array([0.0, 4905.0 * t * t, 0.0])
        contours[frame] = {
            cid: silhouette_contour(camera, shape.mesh, rotation, position, supersample=2)
            for cid, camera in cameras.items()
        }
        positions[frame] = position
    return contours, positions, cameras


@pytest.mark.slow
def test_the_period_of_more_than_a_turn_gives_the_rate() -> None:
    contours, positions, cameras = _scene(1, 600.0, 300)  # 2.3 turns
    period = silhouette_period(contours, positions, cameras, FPS)
    assert period is not None
    # a two-view rig at 300 mm: the views drift by a few degrees along the track
    assert period.rate_rad_s == pytest.approx(600.0, rel=0.01)
    assert abs(period.rate_rad_s - 600.0) <= 3.0 * period.rate_sigma_rad_s
    assert period.period_frames == pytest.approx(2.0 * np.pi * FPS / 600.0, rel=0.01)
    columns = period_columns(period)
    assert columns["spin_source"] == "silhouettes" and np.isnan(columns["spin_axis_x"])


@pytest.mark.slow
@pytest.mark.parametrize("rate", [0.0, 150.0])  # still, and a third of a turn in view
def test_no_rate_without_a_full_turn(rate: float) -> None:
    contours, positions, cameras = _scene(2, rate, 120)
    assert silhouette_period(contours, positions, cameras, FPS) is None


def test_the_frame_rate_is_checked() -> None:
    with pytest.raises(InputError, match="fps"):
        silhouette_period({}, {}, {}, 0.0)
