"""Segmentation and tracking of a small synthetic archive written by fragtrack.synth: the
computation in memory, and the same through the steps' stored chunks."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.store import ArtifactStore
from fragtrack.io.tables import read_table
from fragtrack.schema import TRACKS
from fragtrack.steps.track import track_experiment
from fragtrack.synth.archive import synthesize_archive

N_FRAMES = 32
BAD_FRAME = 17


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    config = SynthConfig(
        experiments=1,
        fragments=3,
        frames=N_FRAMES,
        size_px=320,
        board_views=1,
        sphere_views=1,
        background_frames=5,
        seed=4,
    )
    (folder,) = synthesize_archive(tmp_path_factory.mktemp("archive"), config)
    return folder


def _truth(folder):
    poses = read_table(folder / "ground_truth" / "poses.parquet")
    fragments = read_table(folder / "ground_truth" / "fragments.parquet")
    projections = read_table(folder / "ground_truth" / "projections.parquet")
    # A fragment seen whole (unoccluded, not cut by the border, its box ≥ 3 px from every other
    # box so that it is not merged with a neighbour) by both cameras in every frame must come
    # out as one track over all frames.
    whole = projections[(projections.area_px == projections.full_area_px) & ~projections.truncated]
    isolated = []
    for _, group in projections.groupby(["camera_id", "frame"]):
        boxes = group[["bbox_u0", "bbox_v0", "bbox_u1", "bbox_v1"]].to_numpy()
        for row, box in zip(group.itertuples(), boxes, strict=True):
            others = boxes[group.fragment_id.to_numpy() != row.fragment_id]
            apart = (
                (others[:, 0] > box[2] + 3)
                | (others[:, 2] < box[0] - 3)
                | (others[:, 1] > box[3] + 3)
                | (others[:, 3] < box[1] - 3)
            )
            if apart.all():
                isolated.append(row.Index)
    whole = whole.loc[whole.index.intersection(isolated)]
    counts = whole.groupby("fragment_id").size()
    clean = sorted(int(f) for f, n in counts.items() if n == 2 * N_FRAMES)
    return poses, fragments.set_index("fragment_id"), clean


def _assign(tracks, poses):
    """Track id → (fragment id, per-frame error vectors of its measured rows)."""
    keyed = poses.set_index(["fragment_id", "frame"])
    out = {}
    for track_id, rows in tracks[tracks.status == "measured"].groupby("track_id"):
        raw = rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy()
        best = None
        for fragment_id in poses.fragment_id.unique():
            truth = keyed.loc[[(fragment_id, f) for f in rows.frame], ["tx_mm", "ty_mm", "tz_mm"]]
            error = raw - truth.to_numpy()
            distance = np.linalg.norm(error, axis=1).mean()
            if best is None or distance < best[0]:
                best = (distance, int(fragment_id), error)
        out[int(track_id)] = best[1:]
    return out


def test_fragments_are_tracked_near_their_centre_of_mass(archive, tmp_path):
    experiment = open_experiment(archive)
    result = track_experiment(experiment, PipelineConfig())
    poses, fragments, clean = _truth(archive)
    assert clean, "the synthetic scene should hold at least one unoccluded fragment"
    assigned = _assign(result.tracks, poses)
    for fragment_id in clean:
        tracks = [t for t, (f, _) in assigned.items() if f == fragment_id]
        assert len(tracks) == 1, fragment_id
        rows = result.tracks[result.tracks.track_id == tracks[0]]
        assert rows.frame.min() == 0 and rows.frame.max() == N_FRAMES - 1
        error = assigned[tracks[0]][1]
        diameter = fragments.loc[fragment_id, "equivalent_diameter_mm"]
        # Silhouette centroids are not the centre of mass: a constant offset of a few % of the
        # diameter (benchmarks/RESULTS.md); 10 % bounds it.
        offset = error.mean(axis=0)
        assert np.linalg.norm(offset) < 0.10 * diameter
        # Around that offset the points scatter by the segmentation noise: ~0.01 px of a
        # ~0.3 mm pixel here, plus the slow change of the offset as the view changes.
        jitter = np.sqrt(np.mean(np.sum((error - offset) ** 2, axis=1)))
        assert jitter < 0.05
        smooth = rows[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]].to_numpy()
        truth = poses[poses.fragment_id == fragment_id].sort_values("frame")
        velocity = truth[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy()
        relative = np.linalg.norm(smooth - velocity, axis=1) / np.linalg.norm(velocity, axis=1)
        assert np.median(relative) < 0.02
    outputs = ExperimentStore(ArtifactStore(tmp_path / "store"), experiment.id)
    written = outputs.write_tracking(
        result.detections, result.matches, result.points, result.tracks
    )
    assert len(written) == 4
    assert len(outputs.read_tracking().tracks) == len(result.tracks)
    assert outputs.store.read_table(outputs.keys.tracked, TRACKS).equals(result.tracks)


@pytest.mark.parametrize("damage", ["unreadable", "missing"])
def test_a_bad_or_missing_frame_is_skipped_and_reported(archive, tmp_path, damage):
    import shutil

    copy = tmp_path / "exp"
    shutil.copytree(archive, copy)
    frame_file = copy / "cameras" / "cam1" / "frames" / f"frame_{BAD_FRAME:06d}.png"
    if damage == "unreadable":
        frame_file.write_bytes(b"not a png")
    else:  # dropped by the camera: the folder has a gap
        frame_file.unlink()
    experiment = open_experiment(copy)
    result = track_experiment(experiment, PipelineConfig())
    why = "cannot" if damage == "unreadable" else "has no file"
    assert any(
        f"frame {BAD_FRAME}" in line and "cam1" in line and why in line for line in result.problems
    ), result.problems
    assert BAD_FRAME not in set(result.detections.frame[result.detections.camera_id == "cam1"])
    assert BAD_FRAME in set(result.detections.frame[result.detections.camera_id == "cam0"])
    # Camera 0's detections of that frame are single-view; the tracks coast through it.
    at_bad = result.matches[result.matches.frame == BAD_FRAME]
    assert (at_bad.status == "single_view").all()
    _, _, clean = _truth(copy)
    assigned = _assign(result.tracks, read_table(copy / "ground_truth" / "poses.parquet"))
    for fragment_id in clean:
        tracks = [t for t, (f, _) in assigned.items() if f == fragment_id]
        assert len(tracks) == 1
        rows = result.tracks[result.tracks.track_id == tracks[0]].set_index("frame")
        assert rows.loc[BAD_FRAME, "status"] == "coasted"
        assert len(rows) == N_FRAMES


def test_chunked_pieces_equal_the_whole_run(archive, tmp_path):
    """Background saved and loaded, chunks segmented one by one and stored, then tracked:
    the same tables as track_experiment (what the Prefect tasks do, without Prefect)."""
    import pandas as pd

    from fragtrack.steps.segment import (
        background_model,
        concat_detections,
        frame_chunks,
        segment_chunk,
        skipped_problems,
    )
    from fragtrack.steps.track import track_detections

    experiment = open_experiment(archive)
    config = PipelineConfig()
    outputs = ExperimentStore(ArtifactStore(tmp_path / "store"), experiment.id)
    chunks = []
    for camera_id in experiment.camera_ids[:2]:
        model = background_model(experiment, camera_id, config.segmentation)
        first = outputs.write_background(camera_id, model)
        assert outputs.write_background(camera_id, model) == first  # same bytes
        loaded = outputs.read_background(camera_id)
        np.testing.assert_array_equal(loaded.background_dn, model.background_dn)
        assert loaded.noise_sigma_dn == model.noise_sigma_dn
        for index, numbers in enumerate(frame_chunks(experiment.frame_numbers, 7)):
            detections, skipped = segment_chunk(
                experiment, camera_id, numbers, loaded, config.segmentation
            )
            outputs.write_chunk(camera_id, index, detections, skipped)
            chunks.append((camera_id, index))
    assert len(chunks) == 2 * 5  # 32 frames: 7, 7, 7, 7, 4
    tables, skipped = outputs.read_chunks(chunks)
    problems = [line for camera, lost in skipped.items() for line in skipped_problems(camera, lost)]
    pieces = track_detections(experiment, concat_detections(tables), config, problems)
    whole = track_experiment(experiment, config, chunk_size=50)
    for name in ("detections", "matches", "points", "tracks"):
        pd.testing.assert_frame_equal(
            getattr(pieces, name).reset_index(drop=True),
            getattr(whole, name).reset_index(drop=True),
            check_dtype=False,
            obj=name,
        )
    assert pieces.problems == whole.problems
