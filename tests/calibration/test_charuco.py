"""ChArUco boards (OpenCV's ``CharucoBoard``): rendered, detected, calibrated, also in part."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.calibration import calibrate_intrinsics, detect_board, parse_board
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.synth.targets import BoardSpec, render_board_views

BOARD = BoardSpec("charuco", 9, 7, 4.0)


@pytest.fixture(scope="module")
def camera() -> Camera:
    # 512², f ≈ 1260 px, ≈ 6 px of distortion in the corners
    return Camera("small", 512, 512, 1260.0, 1255.0, 260.4, 251.7, dist=(-0.2, 0.3, 8e-4, -5e-4, 0))


@pytest.fixture(scope="module")
def detected(camera):
    views = render_board_views(camera, BOARD, 8, np.random.default_rng(0))
    return views, [detect_board(view.image, BOARD) for view in views]


def test_charuco_corners_are_found_by_id(detected) -> None:
    views, points = detected
    assert BOARD.n_points == 48 and BOARD.marker_mm == pytest.approx(2.8)
    for view, found in zip(views, points, strict=True):
        assert found is not None and found.shape == (48, 2)
        seen = np.all(np.isfinite(found), axis=1)
        assert seen.sum() >= 40
        error = found[seen] - view.corners_px[seen]
        # OpenCV's interpolation from the markers plus its refinement: ≈ 0.1 px
        assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.25


def test_charuco_calibration_also_from_partial_views(camera, detected) -> None:
    _, points = detected
    result = calibrate_intrinsics(points, BOARD, (512, 512))
    est = result.camera
    assert not result.rejected and result.rms_px < 0.2
    assert abs(est.fx / camera.fx - 1) < 3e-3
    for key in ("cx", "cy"):
        assert abs(getattr(est, key) - getattr(camera, key)) < 3.0 * result.std[key]
    assert result.object_point_rms_mm is not None  # every view saw the whole board
    partial = [p.copy() for p in points]
    for p in partial[:4]:
        p[::2] = np.nan  # four views see only half of the corners
    result = calibrate_intrinsics(partial, BOARD, (512, 512))
    assert result.n_points == sum(int(np.isfinite(p[:, 0]).sum()) for p in partial)
    assert abs(result.camera.fx / camera.fx - 1) < 3e-3
    assert result.object_point_rms_mm is None  # object release needs complete views
    too_few = [p.copy() for p in points]
    too_few[0][5:] = np.nan
    result = calibrate_intrinsics(too_few, BOARD, (512, 512), names=[f"v{i}" for i in range(8)])
    assert "only 5 points seen" in result.rejected["v0"]


def test_charuco_spec_checks() -> None:
    assert parse_board("charuco:5x4", 10.0).n_points == 12
    with pytest.raises(InputError, match="marker_mm"):
        BoardSpec("charuco", 5, 4, 10.0, marker_mm=12.0)
    with pytest.raises(InputError, match="dictionary"):
        BoardSpec("charuco", 5, 4, 10.0, dictionary="DICT_NOPE")
    with pytest.raises(InputError, match="dictionary"):
        BoardSpec("charuco", 20, 20, 10.0, dictionary="DICT_4X4_50")  # 200 markers > 50
    with pytest.raises(InputError, match="ChArUco"):
        BoardSpec("chessboard", 5, 4, 10.0, marker_mm=5.0)
