"""The renderer against geometry it did not compute: a sphere's silhouette.

The perspective image of a sphere is the section of its tangent cone through the projection
centre: for a distortion-free camera an ellipse with the closed-form conic
``C = K^-T (c c^T - (|c|^2 - r^2) I) K^-1``; with distortion, the cone's boundary rays mapped
through ``cv2.projectPoints``. The rendered silhouette is read back from the grey values of the
image (constant-albedo sphere on a uniform backdrop, so coverage = (B - I) / (B - F)).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fragtrack.records import Camera
from fragtrack.synth.render import CameraView, FragmentModel, render_view
from fragtrack.synth.shading import AMBIENT, Backdrop
from fragtrack.synth.shapes import sphere
from fragtrack.synth.texture import make_texture

SIZE = 320
RADIUS_MM = 15.0
CENTRE_CAM_MM = np.array([38.0, -28.0, 300.0])  # 9° off the axis: an elongated ellipse
SPHERE_ALBEDO = 0.2
BACKDROP_ALBEDO = 0.9


def _camera(dist: tuple[float, ...]) -> Camera:
    return Camera(
        camera_id="cam0",
        width=SIZE,
        height=SIZE,
        fx=810.0,
        fy=806.5,
        cx=162.4,
        cy=156.2,
        dist=np.array(dist),
    )


def _render(camera: Camera, supersampling: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Coverage read back from the rendered grey values, and the pixel-centre mask."""
    shape = sphere(RADIUS_MM, subdivisions=6)
    texture = make_texture(
        np.random.default_rng(0), RADIUS_MM, mean_albedo=SPHERE_ALBEDO, contrast=0
    )
    model = FragmentModel(fragment_id=1, shape=shape, texture=texture)
    pose = np.eye(4)
    pose[:3, 3] = CENTRE_CAM_MM
    backdrop = Backdrop(
        point_mm=np.array([0.0, 0.0, 400.0]),
        normal=np.array([0.0, 0.0, -1.0]),
        albedo=np.full((SIZE, SIZE), BACKDROP_ALBEDO, dtype=np.float32),
    )
    result = render_view(
        CameraView.of(camera),
        [model],
        [pose],
        backdrop=backdrop,
        lights=(),
        supersampling=supersampling,
    )
    background, foreground = BACKDROP_ALBEDO * AMBIENT, SPHERE_ALBEDO * AMBIENT
    coverage = (background - result.radiance) / (background - foreground)
    return coverage.astype(np.float64), result.mask


def _moments(weights: np.ndarray) -> tuple[float, np.ndarray]:
    v, u = np.mgrid[0 : weights.shape[0], 0 : weights.shape[1]]
    area = float(weights.sum())
    return area, np.array([(weights * u).sum(), (weights * v).sum()]) / area


def _analytic_ellipse(camera: Camera) -> tuple[float, np.ndarray, float]:
    """Area, centre and perimeter of the silhouette conic of a distortion-free camera."""
    c = CENTRE_CAM_MM
    cone = np.outer(c, c) - (c @ c - RADIUS_MM**2) * np.eye(3)
    k_inv = np.linalg.inv(camera.K)
    conic = -(k_inv.T @ cone @ k_inv)  # sign: positive-definite upper block
    a = conic[:2, :2]
    assert np.all(np.linalg.eigvalsh(a) > 0)
    centre = -np.linalg.solve(a, conic[:2, 2])
    area = -np.pi * np.linalg.det(conic) / np.linalg.det(a) ** 1.5
    # semi-axes for Ramanujan's perimeter
    f_centre = np.linalg.det(conic) / np.linalg.det(a)
    semi = np.sqrt(-f_centre / np.linalg.eigvalsh(a))
    h = ((semi[0] - semi[1]) / (semi[0] + semi[1])) ** 2
    perimeter = np.pi * (semi[0] + semi[1]) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    return float(area), centre, float(perimeter)


def _boundary_polygon(camera: Camera, n: int = 20000) -> np.ndarray:
    """(n, 2) distorted pixels of the tangent cone's boundary rays (cv2.projectPoints)."""
    c = CENTRE_CAM_MM
    axis = c / np.linalg.norm(c)
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    half_angle = np.arcsin(RADIUS_MM / np.linalg.norm(c))
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rays = np.cos(half_angle) * axis + np.sin(half_angle) * (
        np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2)
    )
    uv, _ = cv2.projectPoints(rays * 300.0, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return uv.reshape(-1, 2)


def _polygon_moments(points: np.ndarray) -> tuple[float, np.ndarray, float]:
    x, y = points[:, 0], points[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    centre = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)
    perimeter = float(np.hypot(xn - x, yn - y).sum())
    return abs(float(area)), centre, perimeter


def test_conic_agrees_with_boundary_polygon() -> None:
    # The two analytic references agree with each other (no distortion): guards the formulas.
    camera = _camera((0.0, 0.0, 0.0, 0.0, 0.0))
    area, centre, perimeter = _analytic_ellipse(camera)
    poly_area, poly_centre, poly_perimeter = _polygon_moments(_boundary_polygon(camera))
    assert poly_area == pytest.approx(area, rel=1e-6)
    assert np.allclose(poly_centre, centre, atol=1e-6)
    assert poly_perimeter == pytest.approx(perimeter, rel=1e-4)


# Tolerances. The issue asks for area and centre within 0.5 px; we express the area error as the
# mean offset of the boundary, |ΔA| / perimeter. The grey values carry the 4×4-supersampled
# coverage, whose quantization (1/16 per pixel) averages out along a ~270 px boundary, and the
# icosphere's facets (6 subdivisions) lie at most 6e-5·r ≈ 0.003 px inside the sphere, so the
# rendered silhouette must be far better than 0.5 px: we require 0.02 px. The pixel-centre mask
# quantizes each boundary pixel to 0 or 1: its area and centroid are held to the 0.5 px.
GREY_TOLERANCE_PX = 0.02
MASK_TOLERANCE_PX = 0.5


def test_sphere_silhouette_matches_analytic_ellipse() -> None:
    camera = _camera((0.0, 0.0, 0.0, 0.0, 0.0))
    area, centre, perimeter = _analytic_ellipse(camera)
    coverage, mask = _render(camera)
    rendered_area, rendered_centre = _moments(coverage)
    assert abs(rendered_area - area) / perimeter < GREY_TOLERANCE_PX
    assert np.linalg.norm(rendered_centre - centre) < GREY_TOLERANCE_PX
    mask_area, mask_centre = _moments((mask == 1).astype(np.float64))
    assert abs(mask_area - area) / perimeter < MASK_TOLERANCE_PX
    assert np.linalg.norm(mask_centre - centre) < MASK_TOLERANCE_PX
    # the ellipse is clearly not a circle centred on the sphere centre's image: perspective
    centre_image = camera.K @ (CENTRE_CAM_MM / CENTRE_CAM_MM[2])
    assert np.linalg.norm(centre - centre_image[:2]) > 0.2


def test_distorted_sphere_silhouette_matches_distorted_boundary() -> None:
    # strong barrel distortion and decentring: ~2 px at the sphere's image
    camera = _camera((-0.6, 0.3, 0.002, -0.0015, 0.0))
    area, centre, perimeter = _polygon_moments(_boundary_polygon(camera))
    undistorted_area, undistorted_centre, _ = _analytic_ellipse(camera)
    assert np.linalg.norm(centre - undistorted_centre) > 1.0  # distortion matters here
    coverage, mask = _render(camera)
    rendered_area, rendered_centre = _moments(coverage)
    assert abs(rendered_area - area) / perimeter < GREY_TOLERANCE_PX
    assert np.linalg.norm(rendered_centre - centre) < GREY_TOLERANCE_PX
    mask_area, mask_centre = _moments((mask == 1).astype(np.float64))
    assert abs(mask_area - area) / perimeter < MASK_TOLERANCE_PX
    assert np.linalg.norm(mask_centre - centre) < MASK_TOLERANCE_PX
    assert abs(undistorted_area - area) / perimeter > 0.1


def test_nearer_fragment_hides_farther_one() -> None:
    camera = _camera((0.0, 0.0, 0.0, 0.0, 0.0))
    near = FragmentModel(
        1, sphere(10.0, subdivisions=4), make_texture(np.random.default_rng(1), 10)
    )
    far = FragmentModel(2, sphere(10.0, subdivisions=4), make_texture(np.random.default_rng(2), 10))
    poses = [np.eye(4), np.eye(4)]
    poses[0][:3, 3] = [0.0, 0.0, 280.0]
    poses[1][:3, 3] = [5.0, 0.0, 320.0]
    backdrop = Backdrop(
        np.array([0.0, 0.0, 400.0]),
        np.array([0.0, 0.0, -1.0]),
        np.full((SIZE, SIZE), 0.9, dtype=np.float32),
    )
    result = render_view(CameraView.of(camera), [near, far], poses, backdrop=backdrop, lights=())
    u0, v0 = camera.K[:2] @ (poses[0][:3, 3] / poses[0][2, 3])
    assert result.mask[round(v0), round(u0)] == 1
    assert result.full_area_px[2] > (result.mask == 2).sum() > 0
    assert result.full_area_px[1] == (result.mask == 1).sum()
