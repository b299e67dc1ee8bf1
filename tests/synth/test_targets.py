"""Synthetic calibration targets: board geometry, rendered boards and the sphere target."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fragtrack.camera import project, unproject
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig
from fragtrack.synth.targets import BoardSpec, render_board_views


@pytest.fixture(scope="module")
def rig():
    return make_rig(np.random.default_rng(3))


def _small_camera() -> Camera:
    # A 512² camera with strong distortion (≈ 6 px in the corners) keeps the tests fast.
    return Camera("small", 512, 512, 1260.0, 1255.0, 260.4, 251.7, dist=(-0.2, 0.3, 8e-4, -5e-4, 0))


def test_object_points_follow_opencv_order() -> None:
    chess = BoardSpec("chessboard", 4, 3, 10.0).object_points()
    assert chess.shape == (12, 3)
    assert np.allclose(chess[:5], [[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0], [0, 10, 0]])
    asym = BoardSpec("acircles", 4, 3, 5.0).object_points()
    # every other row is shifted by one spacing; in-row spacing is twice square_mm
    assert np.allclose(asym[:4, 0], [0, 10, 20, 30]) and np.allclose(asym[4:8, 0], [5, 15, 25, 35])
    with pytest.raises(InputError, match="pattern"):
        BoardSpec("ring", 4, 3, 5.0)
    with pytest.raises(InputError, match="cols"):
        BoardSpec("chessboard", 1, 3, 5.0)


@pytest.mark.parametrize(
    ("pattern", "cols", "rows", "square", "tolerance"),
    [
        # Chessboard corners are point-symmetric: cornerSubPix is unbiased; 0.004 full-scale
        # noise on a ~0.6 px edge gives a few hundredths of a pixel.
        ("chessboard", 9, 6, 6.0, 0.08),
        # Circle centres carry the perspective bias of an ellipse's centre (~0.02–0.05 px here).
        ("circles", 7, 5, 8.0, 0.12),
        ("acircles", 4, 9, 5.0, 0.12),
    ],
)
def test_rendered_boards_are_detected_at_their_true_corners(
    pattern: str, cols: int, rows: int, square: float, tolerance: float
) -> None:
    camera = _small_camera()
    board = BoardSpec(pattern, cols, rows, square * 0.6)
    views = render_board_views(camera, board, 3, np.random.default_rng(0))
    errors = []
    for view in views:
        assert view.image.dtype == np.uint8 and view.image.shape == (512, 512)
        assert np.all((view.corners_px > 0) & (view.corners_px < 511))
        if pattern == "chessboard":
            found, corners = cv2.findChessboardCorners(view.image, board.pattern_size)
            corners = cv2.cornerSubPix(
                view.image,
                corners,
                (5, 5),
                (-1, -1),
                (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4),
            )
        else:
            flag = (
                cv2.CALIB_CB_SYMMETRIC_GRID
                if pattern == "circles"
                else cv2.CALIB_CB_ASYMMETRIC_GRID
            )
            found, corners = cv2.findCirclesGrid(view.image, board.pattern_size, flags=flag)
        assert found
        corners = corners.reshape(-1, 2)
        if np.abs(corners - view.corners_px).max() > 3:  # OpenCV may number from the far end
            corners = corners[::-1]
        errors.append(corners - view.corners_px)
    error = np.vstack(errors)
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < tolerance


def test_board_pixels_follow_the_distorted_model() -> None:
    # Noise-free: the pixel nearest a true (distorted) corner of a square sits on the
    # corner's saddle; a pixel half a square away inside a square is fully black or white.
    camera = _small_camera()
    board = BoardSpec("chessboard", 5, 4, 4.0)
    pose = np.eye(4)
    pose[:3, 3] = (-8.0, -6.0, 160.0)
    image = targets.render_board_image(camera, board, pose)
    corners = project(camera, board.object_points() @ pose[:3, :3].T + pose[:3, 3])
    mid = 0.5 * (targets.WHITE + targets.BLACK)
    for u, v in corners:
        value = image[int(np.rint(v)), int(np.rint(u))]
        assert abs(value - mid) < 0.45 * (targets.WHITE - targets.BLACK)
    inside = project(camera, np.array([[2.0, 2.0, 0.0], [6.0, 2.0, 0.0]]) + pose[:3, 3])
    values = [image[int(np.rint(v)), int(np.rint(u))] for u, v in inside]
    assert {round(x, 2) for x in values} == {round(targets.BLACK, 2), round(targets.WHITE, 2)}


def test_bit_depth_and_bad_arguments() -> None:
    camera = _small_camera()
    board = BoardSpec("chessboard", 5, 4, 3.0)
    view = render_board_views(camera, board, 1, np.random.default_rng(1), bit_depth=12)[0]
    assert view.image.dtype == np.uint16 and view.image.max() <= 4095
    with pytest.raises(InputError, match="bit_depth"):
        render_board_views(camera, board, 1, np.random.default_rng(1), bit_depth=10)
    with pytest.raises(InputError, match="n_views"):
        render_board_views(camera, board, 0, np.random.default_rng(1))
    with pytest.raises(InputError, match="max_tilt_deg"):
        render_board_views(camera, board, 1, np.random.default_rng(1), max_tilt_deg=85.0)


def test_narrow_field_design_tilts_rolls_and_covers_the_image(rig) -> None:
    # Poses only (no rendering): the views of fragtrack synth's board for a 1024², f ≈ 2600 px
    # camera have tilts of 30–60°, rolls near 0/90/180/270°, and reach the image corners.
    camera = rig.cameras[0]
    board = BoardSpec("chessboard", 23, 16, 3.0)
    design = targets.NARROW_FIELD_DESIGN
    poses = targets.sample_view_poses(camera, board, 36, np.random.default_rng(2), design)
    local = camera.with_pose(np.eye(3), np.zeros(3))
    tilts, rolls, corners = [], [], []
    for pose in poses:
        rotation = pose[:3, :3]
        tilts.append(np.degrees(np.arccos(abs(rotation[2, 2]))))
        # roll: R = tilt · Rz(roll), the tilt about an in-plane axis is the smallest rotation
        # taking the optical axis to the board normal; undo it and read Rz
        normal = rotation[:, 2]
        axis = np.cross([0.0, 0.0, 1.0], normal)
        angle = np.arcsin(np.linalg.norm(axis))
        angle = angle if normal[2] > 0 else np.pi - angle
        tilt = cv2.Rodrigues(axis / np.linalg.norm(axis) * angle)[0]
        roll = tilt.T @ rotation
        rolls.append(np.degrees(np.arctan2(roll[1, 0], roll[0, 0])) % 360.0)
        uv = project(local.with_pose(rotation, pose[:3, 3]), board.object_points())
        assert np.all((uv > 0) & (uv < camera.width - 1))
        corners.append(uv)
    # the tilt about a random axis composed with the roll: within 30–60° up to rounding
    assert min(tilts) > 29.0 and max(tilts) < 60.5
    # four roll orientations, each used by 9 views, ±15° about them
    rolls = np.array(rolls)
    nearest = np.rint(rolls / 90.0).astype(int) % 4
    assert np.bincount(nearest, minlength=4).tolist() == [9, 9, 9, 9]
    offset = (rolls - 90.0 * nearest + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(offset) <= 15.0 + 1e-6)
    # some board corner comes within 100 px of each image corner (the pattern keeps 1.5 squares
    # of margin inside the image, ≈ 45 px at ≈ 250 mm, i.e. ≈ 65 px along the diagonal)
    points = np.vstack(corners)
    for u in (0.0, camera.width - 1.0):
        for v in (0.0, camera.height - 1.0):
            assert np.min(np.hypot(points[:, 0] - u, points[:, 1] - v)) < 100.0


def test_view_design_checks_its_fields() -> None:
    with pytest.raises(InputError, match="max_tilt_deg"):
        targets.ViewDesign(max_tilt_deg=80.0)
    with pytest.raises(InputError, match="min_tilt_frac"):
        targets.ViewDesign(min_tilt_frac=1.5)
    with pytest.raises(InputError, match="roll_steps"):
        targets.ViewDesign(roll_steps=0)
    with pytest.raises(InputError, match="roll_jitter_deg"):
        targets.ViewDesign(roll_jitter_deg=-1.0)
    with pytest.raises(InputError, match="fill"):
        targets.ViewDesign(fill=(1.2, 0.8))


def test_sphere_layout_is_spread_visible_and_not_coplanar(rig) -> None:
    rng = np.random.default_rng(5)
    layout = targets.sphere_target_layout(rng, rig=rig)
    assert layout.shape == (12, 3)
    distances = np.linalg.norm(layout[:, None] - layout[None], axis=2)
    assert np.min(distances[np.triu_indices(12, 1)]) >= 1.8 * 13.09
    singular = np.linalg.svd(layout - layout.mean(axis=0), compute_uv=False)
    assert singular[-1] / singular[0] >= 0.25
    for camera in rig.cameras:
        uv = project(camera, layout)
        assert np.all((uv > 40) & (uv < camera.width - 40))
    positions = targets.sphere_target_positions(rig, layout, 3, rng)
    assert len(positions) == 3 and np.allclose(positions[0], layout)
    for moved in positions[1:]:
        # a rigid motion: the inter-sphere distances are kept
        moved_d = np.linalg.norm(moved[:, None] - moved[None], axis=2)
        assert np.allclose(moved_d, distances, atol=1e-9)
        assert not np.allclose(moved, layout)
    with pytest.raises(InputError, match="n"):
        targets.sphere_target_layout(rng, n=5)


def test_sphere_images_are_exact_silhouettes(rig) -> None:
    # Pixels whose ray passes > 2 px outside a sphere are backdrop, > 2 px inside are sphere;
    # the analytic edge (σ ≈ 0.58 px) has decayed to < 3e-4 at 2 px.
    rng = np.random.default_rng(7)
    layout = targets.sphere_target_layout(rng, rig=rig)
    camera = rig.cameras[1]
    image = targets.render_sphere_image(camera, layout, 13.09)
    v, u = np.mgrid[0 : camera.height : 3, 0 : camera.width : 3]
    pixels = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    origin, rays = unproject(camera, pixels)
    margin = np.full(len(pixels), -np.inf)
    for centre in layout:
        offset = centre - origin
        distance = np.linalg.norm(offset)
        beta = np.arccos(np.clip(rays @ (offset / distance), -1, 1))
        margin = np.maximum(margin, (np.arcsin(6.545 / distance) - beta) * camera.fx)
    values = image[v.ravel(), u.ravel()]
    assert np.allclose(values[margin > 2.0], targets.SPHERE_BRIGHT, atol=1e-3)
    assert np.allclose(values[margin < -2.0], targets.SPHERE_BACKDROP, atol=1e-3)
    # within ±0.2 px of the silhouette the value is Φ(±0.35) of the way up: 0.35–0.57
    edge = np.abs(margin) < 0.2
    assert edge.sum() > 50 and np.all((values[edge] > 0.3) & (values[edge] < 0.62))
    images = targets.render_sphere_target(rig, layout, 13.09, rng=rng, bit_depth=16)
    assert set(images) == set(rig.camera_ids) and images["cam0"].dtype == np.uint16
