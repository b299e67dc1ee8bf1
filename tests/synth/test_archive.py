"""Every scenario writes an archive that the reader accepts, with consistent ground truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from fragtrack.config import SynthConfig
from fragtrack.io.archive import open_experiment
from fragtrack.io.rigfile import read_rig
from fragtrack.io.tables import read_table
from fragtrack.io.yamlfile import read_yaml_mapping
from fragtrack.schema import GT_FRAGMENTS, GT_POSES, GT_PROJECTIONS
from fragtrack.synth.archive import synthesize_archive
from fragtrack.synth.motion import SCENARIOS

SMALL = SynthConfig(
    experiments=1,
    fragments=3,
    frames=10,
    size_px=160,
    board_views=3,
    background_frames=3,
    seed=11,
)
VARIANTS = {
    "clean": {},
    "overlap": {"fragments": 4},
    "shadow": {"bit_depth": 8},
    "dust": {"bit_depth": 16},
    "rotating": {"cameras": 1},
    "tumbling": {"bit_depth": 8},
}


@pytest.fixture(scope="module")
def archives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, SynthConfig]]:
    out = {}
    for scenario in SCENARIOS:
        config = dataclasses.replace(SMALL, scenario=scenario, **VARIANTS[scenario])
        root = tmp_path_factory.mktemp(scenario)
        (folder,) = synthesize_archive(root, config)
        out[scenario] = (folder, config)
    return out


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_reader_accepts_the_archive(archives: dict, scenario: str) -> None:
    folder, config = archives[scenario]
    experiment = open_experiment(folder)
    assert experiment.camera_ids == tuple(f"cam{i}" for i in range(config.cameras))
    assert experiment.fps == config.fps
    assert 2.3 <= experiment.density_g_cm3 <= 2.8
    assert experiment.frame_range == (0, config.frames - 1)
    assert experiment.ground_truth is not None
    assert experiment.rig.is_close(read_rig(folder / "ground_truth" / "rig.yaml"))
    for camera_id in experiment.camera_ids:
        image = experiment.read_frame(camera_id, config.frames - 1)
        assert image.shape == (config.size_px, config.size_px)
        assert image.dtype == (np.uint8 if config.bit_depth == 8 else np.uint16)
        assert int(image.max()) <= 2**config.bit_depth - 1
        if config.bit_depth == 12:
            assert int(image.max()) <= 4095
        camera = experiment.camera(camera_id)
        assert len(camera.board_images) == config.board_views
        assert len(camera.sphere_images) == config.sphere_views
        assert experiment.background_frames(camera_id).n_frames == config.background_frames
    assert experiment.targets.spheres.centres_mm.shape == (12, 3)
    targets = read_yaml_mapping(folder / "ground_truth" / "targets.yaml")
    assert set(targets["board"]["views"]) == set(experiment.camera_ids)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_ground_truth_tables(archives: dict, scenario: str) -> None:
    folder, config = archives[scenario]
    truth = folder / "ground_truth"
    fragments = read_table(truth / "fragments.parquet", GT_FRAGMENTS)
    poses = read_table(truth / "poses.parquet", GT_POSES)
    assert list(fragments["fragment_id"]) == list(range(1, config.fragments + 1))
    assert fragments["volume_mm3"].between(100.0, 20_000.0).all()
    assert np.allclose(
        fragments["mass_g"], fragments["density_g_cm3"] * fragments["volume_mm3"] / 1e3
    )
    for mesh_file in fragments["mesh_file"]:
        assert (truth / mesh_file).is_file()
    assert len(poses) == config.fragments * config.frames
    quaternion_norm = np.linalg.norm(poses[["qw", "qx", "qy", "qz"]].to_numpy(), axis=1)
    assert np.allclose(quaternion_norm, 1.0)
    scene = read_yaml_mapping(truth / "scene.yaml")
    assert scene["gravity_rig_mm_s2"] == [0.0, 9810.0, 0.0]
    assert scene["scenario"] == scenario


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_masks_match_projections_and_images(archives: dict, scenario: str) -> None:
    folder, config = archives[scenario]
    experiment = open_experiment(folder)
    projections = read_table(folder / "ground_truth" / "projections.parquet", GT_PROJECTIONS)
    assert len(projections) > 0
    full_scale = 2**config.bit_depth - 1
    for camera_id in experiment.camera_ids:
        background = np.mean(
            [experiment.background_frames(camera_id).read(i) for i in range(3)], axis=0
        )
        for frame in (0, config.frames - 1):
            mask = cv2.imread(
                str(folder / "ground_truth" / "masks" / camera_id / f"{frame:06d}.png"),
                cv2.IMREAD_UNCHANGED,
            )
            assert mask.dtype == np.uint16
            rows = projections[(projections.camera_id == camera_id) & (projections.frame == frame)]
            for row in rows.itertuples():
                pixels = mask == row.fragment_id
                assert pixels.sum() == row.area_px
                if row.area_px == 0:
                    continue
                v, u = np.nonzero(pixels)
                assert (u.min(), v.min(), u.max(), v.max()) == (
                    row.bbox_u0,
                    row.bbox_v0,
                    row.bbox_u1,
                    row.bbox_v1,
                )
                assert u.mean() == pytest.approx(row.u_px) and v.mean() == pytest.approx(row.v_px)
                assert row.full_area_px >= row.area_px
            assert set(np.unique(mask)) - {0} == set(rows.fragment_id[rows.area_px > 0])
            image = experiment.read_frame(camera_id, frame).astype(np.float64)
            inside = cv2.erode((mask > 0).astype(np.uint8), np.ones((3, 3))) > 0
            if inside.any():
                # fragments are darker than the lit backdrop by far more than the noise
                # (4/1000 of full scale), except behind dust
                contrast = np.median(background[inside] - image[inside]) / full_scale
                assert contrast > (0.05 if scenario == "dust" else 0.15)
            outside = cv2.dilate((mask > 0).astype(np.uint8), np.ones((9, 9))) == 0
            if scenario in ("clean", "rotating", "tumbling", "overlap"):
                # away from fragments a frame is the background plus noise
                residual = (image[outside] - background[outside]) / full_scale
                assert abs(np.median(residual)) < 0.002
                assert np.std(residual) < 0.01


def test_overlap_scenario_overlaps(archives: dict) -> None:
    folder, _ = archives["overlap"]
    projections = read_table(folder / "ground_truth" / "projections.parquet", GT_PROJECTIONS)
    overlapping = 0
    for (_, _), group in projections.groupby(["camera_id", "frame"]):
        rows = list(group.itertuples())
        for i, a in enumerate(rows):
            for b in rows[i + 1 :]:
                # occlusion: one fragment hides part of the other, or their boxes intersect
                if a.full_area_px > a.area_px or b.full_area_px > b.area_px:
                    overlapping += 1
    assert overlapping > 0


def test_shadow_scenario_darkens_the_backdrop(archives: dict) -> None:
    folder, config = archives["shadow"]
    experiment = open_experiment(folder)
    found = False
    for camera_id in experiment.camera_ids:
        background = experiment.background_frames(camera_id).read(0).astype(np.float64)
        for frame in range(config.frames):
            mask = cv2.imread(
                str(folder / "ground_truth" / "masks" / camera_id / f"{frame:06d}.png"),
                cv2.IMREAD_UNCHANGED,
            )
            image = experiment.read_frame(camera_id, frame).astype(np.float64)
            free = cv2.dilate((mask > 0).astype(np.uint8), np.ones((5, 5))) == 0
            # shadow: backdrop pixels, no fragment, at least 30 % darker than the background
            if ((image < 0.7 * background) & free).sum() > 20:
                found = True
    assert found
