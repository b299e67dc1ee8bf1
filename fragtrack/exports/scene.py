"""An experiment's fragments as one animated glTF scene (``scene.glb``).

Each mesh is stored in its object frame, whose origin is the track's position in each frame
(the smoothed position where there is one, else the Kalman-filtered one: the positions the mesh
was cut from), so a fragment's node follows those positions; its rotation is not animated.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np
import pandas as pd
import trimesh

from fragtrack.errors import InputError, StoreError
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.meshes import SceneFragment, mesh_from_glb, scene_to_glb

log = logging.getLogger(__name__)

SMOOTH = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
FILTERED = ["x_mm", "y_mm", "z_mm"]


def track_positions(tracks: pd.DataFrame, track_id: int) -> tuple[np.ndarray, np.ndarray]:
    """The frames and positions (mm, rig frame) of one track where a position is known."""
    rows = tracks[tracks["track_id"] == track_id].sort_values("frame", kind="stable")
    smooth = rows[SMOOTH].to_numpy(np.float64)
    positions = np.where(np.isfinite(smooth), smooth, rows[FILTERED].to_numpy(np.float64))
    known = np.all(np.isfinite(positions), axis=1)
    return rows["frame"].to_numpy(np.int64)[known], positions[known]


def scene_fragments(
    tracks: pd.DataFrame, meshes_mm: Mapping[int, trimesh.Trimesh]
) -> list[SceneFragment]:
    """The scene's fragments: each mesh with its track's positions (tracks without any are
    left out)."""
    fragments = []
    for track_id, mesh in sorted(meshes_mm.items()):
        frames, positions = track_positions(tracks, track_id)
        if len(frames):
            fragments.append(SceneFragment(int(track_id), mesh, frames, positions))
    return fragments


def experiment_scene(outputs: ExperimentStore, fragments: pd.DataFrame, fps: float) -> bytes | None:
    """``scene.glb`` of the fragments that have a mesh, along the track stage's positions;
    None when no fragment has one. A mesh that cannot be read is left out (with a warning)
    rather than failing the export."""
    meshed = fragments[fragments["mesh_file"].astype(str) != ""]
    meshes = {}
    for track_id in (int(t) for t in meshed["track_id"]):
        try:
            data = outputs.store.read_bytes(outputs.keys.mesh(track_id))
            meshes[track_id], _ = mesh_from_glb(data)
        except (StoreError, InputError) as exc:  # the fragment's own step reports its mesh
            log.warning("scene.glb: fragment %s left out: %s", track_id, exc)
    placed = scene_fragments(outputs.read_tracking().tracks, meshes)
    if not placed:
        return None
    return scene_to_glb(placed, experiment_id=outputs.experiment_id, fps=fps)
