"""The hull from the renderer's anti-aliased silhouettes (Embree ray casting) agrees with the
hull from the analytic pixel coverage, and bounds the true volume."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.segmentation.contours import outer_contour
from fragtrack.shape.hull import fragment_hull
from fragtrack.synth.render import CameraView, FragmentModel, render_view
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shading import default_lights, make_backdrop
from fragtrack.synth.shapes import rock
from fragtrack.synth.texture import make_texture
from tests.shape.scenes import contours_of


def test_rendered_silhouettes_give_the_same_hull():
    rng = np.random.default_rng(21)
    rig = make_rig(rng)
    cameras = {camera.camera_id: camera for camera in rig.cameras}
    shape = rock(rng, 2500.0)
    model = FragmentModel(1, shape, make_texture(rng, shape.bounding_radius_mm))
    lights = default_lights(rig.cameras)
    position = working_point(300.0) + np.array([4.0, -3.0, 2.0])
    pose = np.eye(4)
    pose[:3, 3] = position
    rendered = {}
    for cid, camera in cameras.items():
        view = CameraView.of(camera)
        directions = view.directions_cam @ camera.rotation_cam_from_rig.astype(np.float32)
        backdrop = make_backdrop(camera, directions, 400.0, rng)
        result = render_view(view, [model], [pose], backdrop=backdrop, lights=lights)
        rendered[cid] = outer_contour(result.coverage.astype(np.float64), 0.5)
    from_render = fragment_hull({0: rendered}, cameras, {0: position})
    analytic = fragment_hull(
        contours_of(cameras, shape.mesh, {0: position}), cameras, {0: position}
    )
    assert from_render.ok and analytic.ok
    # The renderer's edge coverage is a 4×4 supersample (1/16 steps: ~0.1 px of iso-line
    # jitter, no bias); the analytic coverage is 16×16. On a ~150 px silhouette the volumes
    # then agree to well within the ±0.5 px band (≈ ±1.5 % here): a third of it.
    band = analytic.volume_band_hi_mm3 / analytic.volume_bound_mm3 - 1.0
    assert from_render.volume_bound_mm3 == pytest.approx(analytic.volume_bound_mm3, rel=0.3 * band)
    assert shape.volume_mm3 <= from_render.volume_band_hi_mm3
