"""Intrinsic calibration against the truth of synthetic board images.

The board of ``fragtrack synth`` (``writer.BOARD``: 23×16 corners of 3 mm) in the views of
``NARROW_FIELD_DESIGN`` (tilts 30–60°, rolls 0/90/180/270°), through camera 0 of the paper-like
rig (1024², f ≈ 2600 px, Brown distortion). Issue 3's synthetic targets: focal length within
0.1 %, principal point within 0.5 px, residual distortion below 0.05 px across the image.
"""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.calibration import calibrate_intrinsics, detect_board
from fragtrack.calibration.compare import residual_distortion_px
from fragtrack.camera import project
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig
from fragtrack.synth.targets import NARROW_FIELD_DESIGN, BoardSpec, render_board_views
from fragtrack.synth.writer import BOARD


@pytest.fixture(scope="module")
def camera():
    return make_rig(np.random.default_rng(0)).cameras[0]


@pytest.fixture(scope="module")
def rendered(camera):
    views = render_board_views(
        camera, BOARD, 16, np.random.default_rng(1), design=NARROW_FIELD_DESIGN
    )
    points = [detect_board(view.image, BOARD) for view in views]
    return views, points


def _oriented(points: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """OpenCV may number a board from its far end: bring ``points`` into the truth's order."""
    if np.abs(points - truth).max() > 3.0:
        points = points[::-1]
    return points


def _assert_focal_and_distortion(est, camera) -> None:
    assert abs(est.fx / camera.fx - 1) < 1e-3 and abs(est.fy / camera.fy - 1) < 1e-3
    assert residual_distortion_px(est, camera) < 0.05


def test_rendered_corners_are_found_within_a_tenth_of_a_pixel(rendered) -> None:
    views, points = rendered
    assert all(p is not None for p in points)  # also the 60° tilts and the 90° rolls
    error = np.vstack(
        [_oriented(p, v.corners_px) - v.corners_px for p, v in zip(points, views, strict=True)]
    )
    rms = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    assert rms < 0.1  # the "0.1 px corner noise"; measured ≈ 0.035 px
    assert np.all(np.abs(error.mean(axis=0)) < 0.01)  # and no bias


def test_intrinsics_from_rendered_boards_meet_all_three_targets(camera, rendered) -> None:
    _, points = rendered
    result = calibrate_intrinsics(points, BOARD, (camera.width, camera.height))
    est = result.camera
    assert not result.rejected
    _assert_focal_and_distortion(est, camera)
    # 16 views × 368 corners at ≈ 0.035 px: σ(cx), σ(cy) ≈ 0.25–0.3 px from the adjustment (the
    # principal point of a ±11° camera is nearly interchangeable with a rotation of the board
    # plus the decentring terms). The target holds here; across 6 cameras the benchmark's worst
    # is 0.35 px — under 2 σ, not 3 σ, of margin (benchmarks/RESULTS.md, Calibration).
    for key, true_value in (("cx", camera.cx), ("cy", camera.cy)):
        error = getattr(est, key) - true_value
        assert abs(error) < 0.5
        assert abs(error) < 3.0 * result.std[key] and result.std[key] < 0.35
    # σ0 (per image coordinate) matches the detection noise: ≈ 0.035 px / √2
    assert 0.015 < result.sigma0_px < 0.035
    # the object-point precision, the paper's 2–3 µm figure: micrometres here too
    assert result.object_point_rms_mm is not None
    assert np.all((result.object_point_rms_mm > 2e-4) & (result.object_point_rms_mm < 5e-3))


def test_intrinsics_from_true_corners_with_tenth_pixel_noise(camera) -> None:
    # The stated condition, 0.1 px corner noise (2D RMS), on the paper's 36 views of
    # the same design: corners are the exact projections of the poses plus Gaussian noise.
    rng = np.random.default_rng(3)
    local = camera.with_pose(np.eye(3), np.zeros(3))
    points = []
    for pose in targets.sample_view_poses(camera, BOARD, 36, rng, NARROW_FIELD_DESIGN):
        truth = project(local.with_pose(pose[:3, :3], pose[:3, 3]), BOARD.object_points())
        points.append(truth + rng.normal(0.0, 0.1 / np.sqrt(2), truth.shape))
    result = calibrate_intrinsics(
        points, BOARD, (camera.width, camera.height), object_point_precision=False
    )
    est = result.camera
    # Focal length and residual distortion meet their targets (worst of 6 cameras in the
    # benchmark: 0.011 %, 0.029 px).
    _assert_focal_and_distortion(est, camera)
    # 0.1 px noise over 36 × 368 corners: σ0 is 0.1/√2 per coordinate
    assert result.sigma0_px == pytest.approx(0.1 / np.sqrt(2), rel=0.05)
    # The principal point target (0.5 px) is NOT met with margin at this noise: σ(cx), σ(cy)
    # ≈ 0.4 px. We check that the error is what the reported std says, and that std.
    for key, true_value in (("cx", camera.cx), ("cy", camera.cy)):
        assert abs(getattr(est, key) - true_value) < 3.0 * result.std[key]
        assert result.std[key] < 0.5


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
