"""Synthetic images of calibration targets: planar boards and the steel-sphere rig target.

Both renderers trace every output pixel through the full Brown model: the pixel is undistorted
to a normalized viewing ray (:func:`fragtrack.camera.pixels_to_normalized` /
:func:`fragtrack.camera.unproject`) which is intersected exactly with the board plane or tested
exactly against each sphere's tangent cone.

Anti-aliasing is analytic rather than by supersampling: every edge (square border, circle rim,
sphere silhouette) is given as a signed distance in board or angular units; dividing by the norm
of its gradient over the pixel grid turns it into a signed distance in pixels, and the pixel
value is the normal CDF of that distance over ``σ_edge = sqrt(blur² + 1/12)`` px (a Gaussian lens
blur of ``blur_sigma_px`` combined with the box of the pixel, whose variance is 1/12 px²). A
chessboard is the product of two such filtered square waves, exact along the edges and
point-symmetric about every inner corner, so that corners carry no rendering bias. Gaussian
sensor noise (``noise_sigma`` × full scale) is added, and the image is quantized to
``bit_depth`` bits (8 → uint8; 12 or 16 → uint16 holding 0…2^bits − 1).

Spheres are rendered bright (polished steel under a diffuse dome light, seen as a uniformly
bright disc) on a dark backdrop. ChArUco boards (markers are not analytic shapes) are texture
mapped from OpenCV's own board image with 4 × 4 supersampling.

Modules: :mod:`fragtrack.board` (BoardSpec, shared with calibration), :mod:`.board_render`
(one board image), :mod:`.board_views` (poses covering the image, rendered views with
truth), :mod:`.spheres` (sphere layout, positions, images), :mod:`.raster` (shared pixel
rays, edges, noise).
"""

from fragtrack.board import DEFAULT_ARUCO_DICTIONARY, PATTERNS, BoardSpec, Pattern
from fragtrack.synth.targets.board_render import render_board_image
from fragtrack.synth.targets.board_views import (
    NARROW_FIELD_DESIGN,
    TargetView,
    ViewDesign,
    _sample_board_pose,
    render_board_views,
    sample_view_poses,
)
from fragtrack.synth.targets.raster import (
    BACKDROP,
    BLACK,
    DEFAULT_BLUR_PX,
    SPHERE_BACKDROP,
    SPHERE_BRIGHT,
    WHITE,
)
from fragtrack.synth.targets.spheres import (
    common_view_point,
    render_sphere_image,
    render_sphere_target,
    sphere_target_layout,
    sphere_target_positions,
)

__all__ = [
    "BACKDROP",
    "BLACK",
    "DEFAULT_ARUCO_DICTIONARY",
    "DEFAULT_BLUR_PX",
    "NARROW_FIELD_DESIGN",
    "PATTERNS",
    "SPHERE_BACKDROP",
    "SPHERE_BRIGHT",
    "WHITE",
    "BoardSpec",
    "Pattern",
    "TargetView",
    "ViewDesign",
    "_sample_board_pose",
    "common_view_point",
    "render_board_image",
    "render_board_views",
    "render_sphere_image",
    "render_sphere_target",
    "sample_view_poses",
    "sphere_target_layout",
    "sphere_target_positions",
]
