"""Calibration of OpenCV's real stereo sample (13 pairs of a 9×6 board, 25 mm squares).

OpenCV's published left-camera calibration (shared/data/opencv_stereo/left_intrinsics.yml):
fx = fy = 535.92 px, (cx, cy) = (342.28, 235.57), RMS 0.39 px with all 13 views, left02
reprojecting at 1.18 px. The issue's targets: focal within 0.5 %, principal point within 2 px,
left02 flagged as the outlier view, RMS after rejection below 0.30 px, and a rig from the pairs
with its epipolar RMS reported.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fragtrack.calibration import (
    calibrate_intrinsics,
    calibrate_rig_from_boards,
    detect_board,
    parse_board,
)
from fragtrack.cli import main
from fragtrack.errors import CalibrationError
from fragtrack.io.calibration_report import read_target_image

OPENCV_FOCAL_PX = 535.92
OPENCV_PRINCIPAL_PX = (342.28, 235.57)
VIEWS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")
BOARD = parse_board("chessboard:9x6", 25.0)


@pytest.fixture(scope="module")
def images(shared_data):
    folder = shared_data / "opencv_stereo"
    return {
        side: [(f"{side}{v}.jpg", read_target_image(folder / f"{side}{v}.jpg")) for v in VIEWS]
        for side in ("left", "right")
    }


def _calibrate(images, side: str, **detect):
    names = [name for name, _ in images[side]]
    points = [detect_board(image, BOARD, **detect) for _, image in images[side]]
    return calibrate_intrinsics(points, BOARD, (640, 480), names=names, camera_id=side), points


def _assert_close_to_opencv(result) -> None:
    cam = result.camera
    for focal in (cam.fx, cam.fy):
        assert abs(focal / OPENCV_FOCAL_PX - 1.0) < 0.005
    assert abs(cam.cx - OPENCV_PRINCIPAL_PX[0]) < 2.0
    assert abs(cam.cy - OPENCV_PRINCIPAL_PX[1]) < 2.0
    assert cam.dist[0] == pytest.approx(-0.27, abs=0.03)  # strong barrel distortion, as OpenCV's


def test_left_camera_with_opencvs_subpixel_window_flags_left02(images) -> None:
    # OpenCV's samples refine corners in an 11-px half window whatever the corner spacing;
    # with it our detector reproduces their outlier view, and rejection removes it.
    result, _ = _calibrate(images, "left", subpix_half_window=11)
    _assert_close_to_opencv(result)
    worst = max(result.per_view_rms_px, key=result.per_view_rms_px.get)
    assert worst == "left02.jpg" and "left02.jpg" in result.rejected
    assert result.per_view_rms_px["left02.jpg"] > 1.0  # OpenCV: 1.18 px
    assert "outlier" in result.rejected["left02.jpg"]
    assert result.rms_px < 0.30


def test_left_camera_with_adaptive_window(images) -> None:
    # The default window (40 % of the corner spacing) does not take in the neighbouring corners
    # of left02's small board: no view is an outlier, and the RMS over all 13 is below 0.30 px.
    result, _ = _calibrate(images, "left")
    _assert_close_to_opencv(result)
    assert result.rms_px < 0.30 and not result.rejected
    assert result.per_view_rms_px["left02.jpg"] < 0.3
    # σ0 is per coordinate and divides by the redundancy 2N − u: √(1/2) of the RMS, a little more
    assert 0.7 * result.rms_px < result.sigma0_px < 0.8 * result.rms_px
    # parameter std from the covariance: sub-pixel for K, and consistent with the residual level
    assert 0.05 < result.std["fx"] < 2.0 and 0.05 < result.std["cx"] < 2.0
    assert result.std["k1"] > 0
    # object-point precision (paper: RMS X, Y, Z): tens of µm for this 640×480 camera
    assert result.object_point_rms_mm is not None
    assert np.all((result.object_point_rms_mm > 0.001) & (result.object_point_rms_mm < 0.2))


def test_stereo_pair_yields_a_rig_with_its_epipolar_rms(images) -> None:
    left, points_left = _calibrate(images, "left")
    right, points_right = _calibrate(images, "right")
    # drop the pairs whose view either camera rejected
    keep = [
        None if (f"left{v}.jpg" in left.rejected or f"right{v}.jpg" in right.rejected) else i
        for i, v in enumerate(VIEWS)
    ]
    p0 = [points_left[i] if i is not None else None for i in keep]
    p1 = [points_right[i] if i is not None else None for i in keep]
    rig = calibrate_rig_from_boards(left.camera, right.camera, BOARD, p0, p1, names=VIEWS)
    # corner noise ~0.2 px per image gives epipolar distances of that order
    assert 0.0 < rig.epipolar_rms_px < 0.4
    assert rig.reprojection_rms_px < 0.4
    cam1 = rig.rig.cameras[1]
    baseline = cam1.center_rig_mm
    # a side-by-side pair: the right camera sits along +X of the left one, a few cm away
    assert (
        abs(baseline[0]) / np.linalg.norm(baseline) > 0.98 and 40 < np.linalg.norm(baseline) < 200
    )
    assert set(rig.details["per_pair_epipolar_rms_px"]) == set(rig.details["pairs_used"])


def test_too_few_views_is_an_error_naming_them(images) -> None:
    points = [detect_board(image, BOARD) for _, image in images["left"][:2]] + [None]
    with pytest.raises(CalibrationError, match=r"only 2 usable board views.*c: board not found"):
        calibrate_intrinsics(points, BOARD, (640, 480), names=["a", "b", "c"])


def test_command_line_json(shared_data, capsys) -> None:
    files = [str(shared_data / "opencv_stereo" / f"left{v}.jpg") for v in VIEWS]
    code = main(
        [
            "calibrate",
            "intrinsics",
            *files,
            "--board",
            "chessboard:9x6",
            "--square-mm",
            "25",
            "--json",
            "--subpix-window",
            "11",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert {"fx", "fy", "cx", "cy", "dist", "rms_px", "per_view_rms_px", "rejected", "std"} <= set(
        result
    )
    assert len(result["dist"]) == 5 and set(result["per_view_rms_px"]) == set(files)
    assert files[1] in result["rejected"]  # left02.jpg
    assert abs(result["fx"] / OPENCV_FOCAL_PX - 1) < 0.005 and result["rms_px"] < 0.30
    assert set(result["std"]) >= {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}


def test_command_line_bad_board_is_an_input_error(shared_data, capsys) -> None:
    image = str(shared_data / "opencv_stereo" / "left01.jpg")
    code = main(["calibrate", "intrinsics", image, "--board", "chess:9x6", "--square-mm", "25"])
    assert code == 2 and "board" in capsys.readouterr().err


def test_experiment_workflow_orients_from_simultaneous_board_pairs(images) -> None:
    from fragtrack.calibration.workflow import calibrate_experiment

    sizes = {"left": (640, 480), "right": (640, 480)}
    result = calibrate_experiment(
        ["left", "right"],
        sizes,
        board=BOARD,
        board_images=images,  # names differ (left01/right01): paired by position
        sphere_images={},
        sphere_diameter_mm=None,
    )
    orientation = result.orientations["right"]
    assert orientation.method == "boards" and orientation.epipolar_rms_px < 0.4
    assert result.rig.camera_ids == ("left", "right")
    assert set(result.intrinsics) == {"left", "right"}
    # pairs that were not taken together do not share an epipolar geometry: a clear error
    shuffled = {"left": images["left"], "right": images["right"][3:] + images["right"][:3]}
    with pytest.raises(CalibrationError, match="same time"):
        calibrate_experiment(
            ["left", "right"],
            sizes,
            board=BOARD,
            board_images=shuffled,
            sphere_images={},
            sphere_diameter_mm=None,
        )
