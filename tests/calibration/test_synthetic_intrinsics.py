"""Intrinsic calibration against the truth of synthetic board images.

The foundation's board (9×6 inner corners, 6 mm squares, as ``fragtrack synth`` writes) is
rendered 16 times through camera 0 of the paper-like rig (1024², f ≈ 2600 px, Brown
distortion). Issue 3's synthetic targets: focal length within 0.1 %, principal point within
0.5 px, residual distortion below 0.05 px across the image.
"""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.calibration import calibrate_intrinsics, detect_board
from fragtrack.calibration.compare import residual_distortion_px
from fragtrack.camera import project
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig
from fragtrack.synth.targets import BoardSpec, render_board_views

BOARD = BoardSpec("chessboard", 9, 6, 6.0)


@pytest.fixture(scope="module")
def camera():
    return make_rig(np.random.default_rng(0)).cameras[0]


@pytest.fixture(scope="module")
def rendered(camera):
    views = render_board_views(camera, BOARD, 16, np.random.default_rng(1))
    points = [detect_board(view.image, BOARD) for view in views]
    return views, points


def _oriented(points: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """OpenCV may number a board from its far end: bring ``points`` into the truth's order."""
    if np.abs(points - truth).max() > 3.0:
        points = points[::-1]
    return points


def test_rendered_corners_are_found_within_a_tenth_of_a_pixel(rendered) -> None:
    views, points = rendered
    assert all(p is not None for p in points)
    error = np.vstack(
        [_oriented(p, v.corners_px) - v.corners_px for p, v in zip(points, views, strict=True)]
    )
    rms = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    assert rms < 0.1  # the "0.1 px corner noise"; measured ≈ 0.03 px
    assert np.all(np.abs(error.mean(axis=0)) < 0.01)  # and no bias


def test_intrinsics_from_rendered_boards(camera, rendered) -> None:
    _, points = rendered
    result = calibrate_intrinsics(points, BOARD, (camera.width, camera.height))
    est = result.camera
    assert not result.rejected
    # Targets met: focal length within 0.1 %, residual distortion below 0.05 px.
    assert abs(est.fx / camera.fx - 1) < 1e-3 and abs(est.fy / camera.fy - 1) < 1e-3
    assert residual_distortion_px(est, camera) < 0.05
    # The principal point: with f ≈ 2600 px on a 1024² sensor (±11° field) it is correlated with
    # the decentring terms and the board tilts; its std from the adjustment is ≈ 0.8 px for
    # these 16 views of 54 corners, so the 0.5 px target is NOT met by this board set (see the
    # benchmark). We check that the error is what the reported std says (3 σ).
    for key, true_value in (("cx", camera.cx), ("cy", camera.cy)):
        error = getattr(est, key) - true_value
        assert abs(error) < 3.0 * result.std[key]
        assert result.std[key] < 1.5
    # σ0 (per image coordinate) matches the detection noise: ≈ 0.03 px / √2
    assert 0.01 < result.sigma0_px < 0.04


def test_intrinsics_from_true_corners_with_tenth_pixel_noise(camera) -> None:
    # The stated condition, 0.1 px corner noise (2D RMS), on the paper's 36 views:
    # corners are the exact projections of the rendered poses plus Gaussian noise.
    rng = np.random.default_rng(3)
    grid = [(a, b) for a in (0.25, 0.5, 0.75) for b in (0.25, 0.5, 0.75)]
    local = camera.with_pose(np.eye(3), np.zeros(3))
    points = []
    for index in range(36):
        pose = targets._sample_board_pose(camera, BOARD, rng, grid[index % 9], 45.0)
        truth = project(local.with_pose(pose[:3, :3], pose[:3, 3]), BOARD.object_points())
        points.append(truth + rng.normal(0.0, 0.1 / np.sqrt(2), truth.shape))
    result = calibrate_intrinsics(points, BOARD, (camera.width, camera.height))
    est = result.camera
    assert abs(est.fx / camera.fx - 1) < 1e-3 and abs(est.fy / camera.fy - 1) < 1e-3
    # 0.1 px noise over 36 × 54 corners: σ0 is 0.1/√2 per coordinate
    assert result.sigma0_px == pytest.approx(0.1 / np.sqrt(2), rel=0.1)
    for key, true_value in (("cx", camera.cx), ("cy", camera.cy)):
        assert abs(getattr(est, key) - true_value) < 3.0 * result.std[key]
    assert residual_distortion_px(est, camera) < 0.15  # 3× the noise-free target's 0.05 px


def test_circle_grid_meets_all_three_targets(camera) -> None:
    # A symmetric circle grid of the same size (9×6 circles, 6 mm pitch): blob centroids average
    # every edge pixel of a circle, ≈ 0.006 px of noise against ≈ 0.03 px for chessboard corners
    # (the perspective offset of a 1.5 mm circle's centre, < 0.01 px here, is absorbed). Ten
    # views give σ(cx), σ(cy) ≈ 0.15 px, so the 0.5 px target holds at > 3 σ.
    board = BoardSpec("circles", 9, 6, 6.0)
    views = render_board_views(camera, board, 10, np.random.default_rng(4))
    points = [detect_board(view.image, board) for view in views]
    result = calibrate_intrinsics(points, board, (camera.width, camera.height))
    est = result.camera
    assert not result.rejected and result.rms_px < 0.02
    assert abs(est.fx / camera.fx - 1) < 1e-3 and abs(est.fy / camera.fy - 1) < 1e-3
    assert abs(est.cx - camera.cx) < 0.5 and abs(est.cy - camera.cy) < 0.5
    assert max(result.std["cx"], result.std["cy"]) < 0.5 / 3.0
    assert residual_distortion_px(est, camera) < 0.05
