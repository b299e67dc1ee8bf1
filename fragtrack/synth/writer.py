"""Writing a synthetic experiment as an archive folder (docs/archive.md) with ground truth.

The only module of :mod:`fragtrack.synth` that touches files, and only through
:mod:`fragtrack.io`. Frames can be rendered by several processes: each worker rebuilds the
experiment's plan from its seed (plans are deterministic), renders its share of frames and
writes them, so the result does not depend on the number of workers. Workers are started with
``spawn``: a script that calls :func:`write_experiment` with ``workers > 1`` needs the usual
``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import trimesh

from fragtrack.config import SynthConfig
from fragtrack.errors import InputError
from fragtrack.io.archive import experiment_layout, write_experiment_yaml, write_frame
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.io.rigfile import write_rig
from fragtrack.io.tables import write_table
from fragtrack.io.yamlfile import write_yaml
from fragtrack.lifeline import end_with_parent
from fragtrack.schema import GT_FRAGMENTS, GT_POSES, GT_PROJECTIONS, from_records
from fragtrack.synth import targets
from fragtrack.synth.experiment import (
    ExperimentPlan,
    fragments_table,
    plan_experiment,
    poses_table,
    render_background,
    render_frame,
    scene_description,
)
from fragtrack.synth.rig import GRAVITY_RIG_MM_S2

Progress = Callable[[int], None]
BOARD = targets.BoardSpec(pattern="chessboard", cols=23, rows=16, square_mm=3.0)
"""The calibration board: 23 × 16 inner corners of 3 mm (66 × 45 mm of pattern). For f ≈ 2600 px
on 1024², 36 views give σ ≈ 0.16 px for the principal point at the rendered corners' 0.035 px
of noise, 0.4 px at 0.1 px (the foundation's 9 × 6 of 6 mm: ~2 px; benchmarks/RESULTS.md)."""
BOARD_VIEWS = targets.NARROW_FIELD_DESIGN
"""Views of the board: tilts 30–60°, rolls 0/90/180/270° ± 15°, pattern 1.0–1.4 × the image."""
SPHERE_DIAMETER_MM = 13.09
SPHERE_VOLUME_MM = (110.0, 110.0, 110.0)
"""Box the 12 sphere centres are drawn in (about the common field of view of 120 mm)."""
EXPOSURE_S = 2e-6
"""Shutter time written to experiment.yaml: 2 µs keeps motion blur below 0.25 px at 5 m/s (the
renderer draws none)."""
_CHUNK_FRAMES = 25
_TARGET_STREAM = 7919


def frame_file(frame: int) -> str:
    """File name of frame ``frame`` in a camera's frame folder."""
    return f"frame_{frame:06d}.png"


def mask_file(frame: int) -> str:
    """File name of frame ``frame``'s instance mask in ``ground_truth/masks/<camera>/``."""
    return f"{frame:06d}.png"


def _write_frames(
    folder: Path, plan: ExperimentPlan, camera_id: str, frames: list[int]
) -> list[dict[str, object]]:
    layout = experiment_layout(folder, camera_id)
    rows: list[dict[str, object]] = []
    for frame in frames:
        rendered = render_frame(plan, camera_id, frame)
        write_frame(layout.at(layout.frames) / frame_file(frame), rendered.image)
        write_frame(layout.at(layout.masks) / mask_file(frame), rendered.mask)
        rows.extend(rendered.projections)
    return rows


def _write_backgrounds(folder: Path, plan: ExperimentPlan, camera_id: str) -> None:
    layout = experiment_layout(folder, camera_id)
    for index in range(plan.config.background_frames):
        image = render_background(plan, camera_id, index)
        write_frame(layout.at(layout.background) / f"background_{index:06d}.png", image)


Job = tuple[str, str, tuple[int, ...]]
"""(kind, camera id, frames): kind is ``frames``, ``background`` or ``targets``."""


def _run_job(folder: Path, plan: ExperimentPlan, job: Job) -> tuple[int, Any]:
    """Do one job; return the number of frames it wrote and its result."""
    kind, camera_id, frames = job
    if kind == "frames":
        return len(frames), _write_frames(folder, plan, camera_id, list(frames))
    if kind == "background":
        _write_backgrounds(folder, plan, camera_id)
        return 0, None
    return 0, _write_targets(folder, plan)


_WORKER_PLANS: dict[tuple[str, int], ExperimentPlan] = {}


def _worker_job(
    folder: str, experiment_id: str, config: SynthConfig, seed: int, job: Job
) -> tuple[int, Any]:
    key = (experiment_id, seed)
    if key not in _WORKER_PLANS:
        _WORKER_PLANS.clear()
        _WORKER_PLANS[key] = plan_experiment(experiment_id, config, seed)
    return _run_job(Path(folder), _WORKER_PLANS[key], job)


def _render_all(
    folder: Path, plan: ExperimentPlan, workers: int, progress: Progress | None
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Write frames, masks, background frames and target images; return the projections
    table and the targets' truth. Jobs run in ``workers`` processes (``spawn``)."""
    jobs: list[Job] = [("targets", "", ())]
    jobs += [("background", camera_id, ()) for camera_id in plan.rig.camera_ids]
    jobs += [
        ("frames", camera_id, tuple(plan.frames[start : start + _CHUNK_FRAMES]))
        for camera_id in plan.rig.camera_ids
        for start in range(0, plan.config.frames, _CHUNK_FRAMES)
    ]
    results: list[tuple[int, Any]] = []
    if workers <= 1:
        for job in jobs:
            results.append(_run_job(folder, plan, job))
            if progress is not None and results[-1][0]:
                progress(results[-1][0])
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=end_with_parent,  # a killed parent leaves no renderer behind
            initargs=(os.getpid(),),
        ) as pool:
            futures = [
                pool.submit(
                    _worker_job, str(folder), plan.experiment_id, plan.config, plan.seed, job
                )
                for job in jobs
            ]
            for future in futures:
                results.append(future.result())
                if progress is not None and results[-1][0]:
                    progress(results[-1][0])
    truth = results[0][1]
    rows = [
        row
        for (kind, _, _), (_, result) in zip(jobs, results, strict=True)
        if kind == "frames"
        for row in result
    ]
    table = from_records(rows, GT_PROJECTIONS)
    table = table.sort_values(["camera_id", "frame", "fragment_id"]).reset_index(drop=True)
    return table, truth


def _write_targets(folder: Path, plan: ExperimentPlan) -> dict[str, Any]:
    """Board images per camera, sphere-target images, the layout file; returns the truth."""
    config = plan.config
    rng = np.random.default_rng([plan.seed, _TARGET_STREAM])
    truth: dict[str, Any] = {"board": {**vars(BOARD), "views": {}}, "spheres": {}}
    for camera in plan.rig.cameras:
        layout = experiment_layout(folder, camera.camera_id)
        views = targets.render_board_views(
            camera,
            BOARD,
            config.board_views,
            rng,
            bit_depth=config.bit_depth,
            noise_sigma=config.noise_sigma,
            design=BOARD_VIEWS,
        )
        entries = []
        for index, view in enumerate(views):
            name = f"board_{index:03d}.png"
            write_frame(layout.at(layout.board) / name, view.image)
            entries.append({"image": name, "cam_from_board": view.cam_from_board.tolist()})
        truth["board"]["views"][camera.camera_id] = entries
    centres = targets.sphere_target_layout(
        rng, diameter_mm=SPHERE_DIAMETER_MM, volume_mm=SPHERE_VOLUME_MM, rig=plan.rig
    )
    positions = targets.sphere_target_positions(
        plan.rig, centres, config.sphere_views, rng, diameter_mm=SPHERE_DIAMETER_MM
    )
    images = []
    for index, position in enumerate(positions):
        rendered = targets.render_sphere_target(
            plan.rig,
            position,
            SPHERE_DIAMETER_MM,
            bit_depth=config.bit_depth,
            noise_sigma=config.noise_sigma,
            rng=rng,
        )
        name = f"spheres_{index:03d}.png"
        for camera_id, image in rendered.items():
            layout = experiment_layout(folder, camera_id)
            write_frame(layout.at(layout.spheres) / name, image)
        images.append({"image": name, "centres_rig_mm": position.tolist()})
    centroid = centres.mean(axis=0)
    any_layout = experiment_layout(folder, plan.rig.camera_ids[0])
    write_yaml(
        any_layout.at(any_layout.sphere_layout),
        {
            "diameter_mm": SPHERE_DIAMETER_MM,
            "centres_mm": (centres - centroid).tolist(),
        },
    )
    truth["spheres"] = {
        "diameter_mm": SPHERE_DIAMETER_MM,
        "layout_origin_rig_mm": centroid.tolist(),
        "layout_axes": "parallel to the rig frame",
        "positions": images,
    }
    return truth


def _mesh_bytes(mesh: trimesh.Trimesh) -> bytes:
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary")


def write_experiment(
    folder: str | os.PathLike[str],
    experiment_id: str,
    config: SynthConfig,
    seed: int,
    *,
    progress: Progress | None = None,
) -> Path:
    """Generate one synthetic experiment and write it to ``folder``.

    Parameters
    ----------
    folder : path
        The experiment folder (created).
    experiment_id : str
        Its id.
    config : SynthConfig
        What to generate; ``config.workers`` processes render the frames.
    seed : int
        The experiment's seed.
    progress : callable, optional
        Called with the number of frames just written (for a progress bar).

    Returns
    -------
    Path
        The experiment folder.
    """
    if int(config.workers) != config.workers or config.workers < 1:
        raise InputError(f"is {config.workers}", field="workers", expected="an integer ≥ 1")
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()):
        raise InputError(
            "exists and is not empty",
            path=folder,
            expected="a new or empty folder (old frames would mix with the new ones)",
        )
    plan = plan_experiment(experiment_id, config, seed)
    projections, truth_targets = _render_all(folder, plan, int(config.workers), progress)
    ground_truth = folder / "ground_truth"
    write_rig(folder / "rig.yaml", plan.rig)
    write_rig(ground_truth / "rig.yaml", plan.rig)
    cameras = []
    for camera_id in plan.rig.camera_ids:
        layout = experiment_layout(folder, camera_id)
        entry: dict[str, Any] = {
            "id": camera_id,
            "frames": layout.frames,
            "first_frame": 0,
            "bit_depth": config.bit_depth,
        }
        if config.background_frames:
            entry["background"] = layout.background
        entry["board_images"] = layout.board
        entry["sphere_images"] = layout.spheres
        cameras.append(entry)
    mesh_files = []
    for model in plan.fragments:
        name = f"meshes/fragment_{model.fragment_id:03d}.ply"
        write_bytes_atomic(ground_truth / name, _mesh_bytes(model.shape.mesh))
        mesh_files.append(name)
    write_table(ground_truth / "fragments.parquet", fragments_table(plan, mesh_files), GT_FRAGMENTS)
    write_table(ground_truth / "poses.parquet", poses_table(plan), GT_POSES)
    write_table(ground_truth / "projections.parquet", projections, GT_PROJECTIONS)
    write_yaml(ground_truth / "targets.yaml", truth_targets)
    write_yaml(ground_truth / "scene.yaml", scene_description(plan))
    first = experiment_layout(folder, plan.rig.camera_ids[0])
    write_experiment_yaml(
        folder,
        {
            "id": experiment_id,
            "fps": config.fps,
            "exposure_s": EXPOSURE_S,
            "density_g_cm3": plan.density_g_cm3,
            "gravity_rig_mm_s2": [float(v) for v in GRAVITY_RIG_MM_S2],
            "frame_range": [0, config.frames - 1],
            "calibration": first.rig,
            "notes": (
                f"synthetic ({config.scenario}, seed {seed}, {config.fragments} fragments); "
                "gravity along +Y of the rig frame (camera 0's image down), 9810 mm/s²"
            ),
            "targets": {
                "board": {
                    "pattern": BOARD.pattern,
                    "cols": BOARD.cols,
                    "rows": BOARD.rows,
                    "square_mm": BOARD.square_mm,
                },
                "spheres": {"diameter_mm": SPHERE_DIAMETER_MM, "layout": first.sphere_layout},
            },
            "cameras": cameras,
        },
    )
    return folder
