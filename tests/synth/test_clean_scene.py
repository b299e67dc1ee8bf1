"""`clean`: no two silhouettes come within the gap in either camera in any frame."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from fragtrack.config import SynthConfig
from fragtrack.synth.clearance import DIRECTIONS, hull, outline, separation_px
from fragtrack.synth.experiment import _STREAMS, plan_experiment, render_frame
from fragtrack.synth.motion import plan_trajectories
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shapes import random_shape

CONFIG = SynthConfig()  # 5 fragments, 500 frames, 1024², 12 500 fps


@pytest.fixture(scope="module")
def plan():
    return plan_experiment("c", CONFIG, 0)


def _exact_outlines(plan) -> list[list]:
    """Every fragment's k-DOP in every camera, vertices projected in every frame."""
    times = np.arange(plan.config.frames) / plan.config.fps
    result = []
    for model, trajectory in zip(plan.fragments, plan.trajectories, strict=True):
        vertices, _ = hull(np.asarray(model.shape.mesh.vertices))
        centres = trajectory.position(times)
        result.append(
            [
                outline(camera, vertices, trajectory.rotation0, centres, key_every=1)
                for camera in plan.rig.cameras
            ]
        )
    return result


def test_every_frame_keeps_the_gap(plan) -> None:
    outlines = _exact_outlines(plan)
    for i in range(len(outlines)):
        for j in range(i + 1, len(outlines)):
            for c in range(len(plan.rig.cameras)):
                # key frames every 20 frames in the plan; every frame here
                assert separation_px(outlines[i][c], outlines[j][c]).min() >= CONFIG.clean_gap_px


def test_rendered_masks_keep_the_gap_where_closest(plan) -> None:
    """The true instance masks at each camera's tightest frame: ≥ 8 px between fragments."""
    outlines = _exact_outlines(plan)
    for c, camera in enumerate(plan.rig.cameras):
        pairs = [
            separation_px(outlines[i][c], outlines[j][c])
            for i in range(len(outlines))
            for j in range(i + 1, len(outlines))
        ]
        closest = np.min(pairs, axis=0)
        frame = int(np.argmin(closest))
        mask = render_frame(plan, camera.camera_id, frame).mask
        ids = [fid for fid in np.unique(mask) if fid]
        assert len(ids) >= 2  # the tightest frame has two fragments in view
        for fid in ids:
            # distance of every pixel centre to the nearest pixel of fragment fid
            distance = ndimage.distance_transform_edt(mask != fid)
            others = (mask != fid) & (mask != 0)
            assert distance[others].min() >= CONFIG.clean_gap_px
            # and the k-DOP holds the fragment's pixels (projections of pixel centres)
            vv, uu = np.nonzero(mask == fid)
            along = np.column_stack([uu, vv]) @ DIRECTIONS.T
            box = outlines[fid - 1][c]
            assert np.all(along >= box.low[frame] - 0.5)
            assert np.all(along <= box.high[frame] + 0.5)


def test_default_sizes_fit_for_seeds_0_to_19() -> None:
    """Placement does not fail for the default size range (10–34 mm equivalent diameters)."""
    wp = working_point(CONFIG.working_distance_mm)
    for seed in range(20):
        streams = dict(
            zip(_STREAMS, np.random.SeedSequence(seed).spawn(len(_STREAMS)), strict=True)
        )
        rng = {name: np.random.default_rng(stream) for name, stream in streams.items()}
        rig = make_rig(rng["rig"])
        shapes = [random_shape(rng["shapes"], CONFIG.volume_range_mm3) for _ in range(5)]
        planned = plan_trajectories(
            rng["motion"],
            rig,
            [shape.bounding_radius_mm for shape in shapes],
            scenario="clean",
            duration_s=CONFIG.frames / CONFIG.fps,
            working_point_mm=wp,
            frames=CONFIG.frames,
            hull_vertices_mm=[np.asarray(shape.mesh.vertices) for shape in shapes],
        )
        assert len(planned) == 5
        assert all(trajectory.spin_rad_s == 0.0 for trajectory in planned)
