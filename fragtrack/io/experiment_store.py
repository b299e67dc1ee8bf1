"""One experiment's outputs in the artifact store: every key, read and write goes through here.

The steps (:mod:`fragtrack.steps`) never build a key: they ask :class:`ExperimentStore` to write
what they computed and get back ``{key: sha256}`` of what was written, which the manifest
records as the step's outputs. Adding a stage output means a method here and a call in the
step's module, nothing else.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fragtrack.io.store import ArtifactStore, ExperimentKeys
from fragtrack.schema import DETECTIONS, FRAGMENTS, MATCHES, POINTS, SFM_POSES, TRACKS, empty
from fragtrack.segmentation.background import BackgroundModel

Outputs = dict[str, str]
"""Store key → SHA-256 of the bytes written there."""

_TRACKING_KEPT = 4
_TRACKING: dict[tuple[str, ...], TrackingTables] = {}
_TRACKING_LOCK = threading.Lock()


@dataclass(frozen=True, eq=False)
class TrackingTables:
    """The tables the shape steps read (the track stage's tracks, with silhouette centres)."""

    tracks: pd.DataFrame
    detections: pd.DataFrame
    points: pd.DataFrame


class ExperimentStore:
    """The artifacts of experiment ``experiment_id`` in ``store`` (layout: :class:`ExperimentKeys`).

    Parameters
    ----------
    store : ArtifactStore
    experiment_id : str
        A checked experiment id.

    Examples
    --------
    >>> from fragtrack.io.store import ArtifactStore
    >>> import tempfile
    >>> outputs = ExperimentStore(ArtifactStore(tempfile.mkdtemp()), "exp-1").write_report("# x")
    >>> list(outputs)
    ['exp-1/report.md']
    """

    def __init__(self, store: ArtifactStore, experiment_id: str) -> None:
        self.store = store
        self.experiment_id = experiment_id
        self.keys = ExperimentKeys(experiment_id)
        self._tracking: TrackingTables | None = None

    def __repr__(self) -> str:
        return f"ExperimentStore({self.store.url!r}, {self.experiment_id!r})"

    # -- validation ------------------------------------------------------------------------

    def write_summary(self, description: Mapping[str, Any]) -> Outputs:
        """The experiment's description as validated (``experiment.json``)."""
        key = self.keys.summary
        return {key: self.store.write_json(key, dict(description))}

    # -- segmentation ----------------------------------------------------------------------

    def write_background(self, camera_id: str, model: BackgroundModel) -> Outputs:
        """One camera's background model (arrays, ``.npz``)."""
        key = self.keys.background(camera_id)
        arrays = {
            "background": model.background,
            "background_dn": model.background_dn,
            "noise_sigma_dn": np.float64(model.noise_sigma_dn),
            "bit_depth": np.int64(model.bit_depth),
            "n_frames": np.int64(model.n_frames),
        }
        return {key: self.store.write_arrays(key, arrays)}

    def read_background(self, camera_id: str) -> BackgroundModel:
        arrays = self.store.read_arrays(self.keys.background(camera_id))
        return BackgroundModel(
            background=arrays["background"],
            background_dn=arrays["background_dn"],
            noise_sigma_dn=float(arrays["noise_sigma_dn"]),
            bit_depth=int(arrays["bit_depth"]),
            n_frames=int(arrays["n_frames"]),
        )

    def write_chunk(
        self, camera_id: str, index: int, detections: pd.DataFrame, skipped: Mapping[int, str]
    ) -> Outputs:
        """One frame chunk's detections and the frames it could not read (with why)."""
        table = self.keys.detection_chunk(camera_id, index)
        lost = self.keys.chunk_skipped(camera_id, index)
        return {
            table: self.store.write_table(table, detections, DETECTIONS),
            lost: self.store.write_json(lost, {"skipped": {str(n): w for n, w in skipped.items()}}),
        }

    def read_chunks(
        self, chunks: Sequence[tuple[str, int]]
    ) -> tuple[list[pd.DataFrame], dict[str, dict[int, str]]]:
        """The detection tables of ``(camera_id, index)`` chunks in that order, and per camera
        the frames that could not be read."""
        tables = []
        skipped: dict[str, dict[int, str]] = {}
        for camera_id, index in chunks:
            tables.append(
                self.store.read_table(self.keys.detection_chunk(camera_id, index), DETECTIONS)
            )
            lost = self.store.read_json(self.keys.chunk_skipped(camera_id, index))["skipped"]
            skipped.setdefault(camera_id, {}).update({int(n): w for n, w in lost.items()})
        return tables, skipped

    # -- tracking --------------------------------------------------------------------------

    def write_tracking(
        self,
        detections: pd.DataFrame,
        matches: pd.DataFrame,
        points: pd.DataFrame,
        tracks: pd.DataFrame,
    ) -> Outputs:
        """The track stage's four tables; its tracks go to ``tracking/tracks.parquet`` (the
        export writes the final ``tracks.parquet``: one writer per key)."""
        self._tracking = None
        return {
            key: self.store.write_table(key, frame, schema)
            for key, frame, schema in (
                (self.keys.detections, detections, DETECTIONS),
                (self.keys.matches, matches, MATCHES),
                (self.keys.points, points, POINTS),
                (self.keys.tracked, tracks, TRACKS),
            )
        }

    def read_tracking(self) -> TrackingTables:
        """Tracks, detections and points of the track stage, read once per instance and, for
        a local store, once per process while the files are unchanged (every fragment's
        shape unit reads them: an experiment's fragments in one process share one read)."""
        if self._tracking is not None:
            return self._tracking
        keys = (self.keys.tracked, self.keys.detections, self.keys.points)
        stamp = None
        if self.store.local:
            stamp = (self.store.url, *(self.store.stored_digest(key) for key in keys))
            cached = _TRACKING.get(stamp)
            if cached is not None:
                self._tracking = cached
                return cached
        self._tracking = TrackingTables(
            tracks=self.store.read_table(self.keys.tracked, TRACKS),
            detections=self.store.read_table(self.keys.detections, DETECTIONS),
            points=self.store.read_table(self.keys.points, POINTS),
        )
        if stamp is not None:
            with _TRACKING_LOCK:
                while len(_TRACKING) >= _TRACKING_KEPT:
                    _TRACKING.pop(next(iter(_TRACKING)))
                _TRACKING[stamp] = self._tracking
        return self._tracking

    def track_ids(self) -> list[int]:
        """The fragments (track ids) the track stage found, sorted."""
        tracks = self.read_tracking().tracks
        return sorted(int(t) for t in tracks["track_id"].unique())

    # -- shape, one fragment ---------------------------------------------------------------

    def _row_key(self, track_id: int) -> str:
        return f"{self.experiment_id}/fragment_rows/{int(track_id)}.parquet"

    def _centred_key(self, track_id: int) -> str:
        return f"{self.experiment_id}/centred_tracks/{int(track_id)}.parquet"

    def write_fragment_row(self, track_id: int, row: pd.DataFrame) -> Outputs:
        """One fragment's row of the fragments table (merged by the export)."""
        key = self._row_key(track_id)
        return {key: self.store.write_table(key, row, FRAGMENTS)}

    def read_fragment_rows(self, track_ids: Iterable[int]) -> list[pd.DataFrame]:
        return [self.store.read_table(self._row_key(t), FRAGMENTS) for t in track_ids]

    def write_mesh(self, track_id: int, glb: bytes) -> Outputs:
        key = self.keys.mesh(int(track_id))
        return {key: self.store.write_bytes(key, glb)}

    def write_centred_track(self, track_id: int, rows: pd.DataFrame) -> Outputs:
        """One fragment's track rows re-centred on its hull or SfM centre of mass."""
        key = self._centred_key(track_id)
        return {key: self.store.write_table(key, rows, TRACKS)}

    def read_centred_track(self, track_id: int) -> pd.DataFrame | None:
        key = self._centred_key(track_id)
        return self.store.read_table(key, TRACKS) if self.store.exists(key) else None

    def sfm_key(self, track_id: int) -> str:
        return f"{self.experiment_id}/sfm/{int(track_id)}.parquet"

    def write_sfm_poses(self, track_id: int, poses: pd.DataFrame) -> Outputs:
        """A rotating fragment's orientations and centres per registered frame (SfM)."""
        key = self.sfm_key(track_id)
        return {key: self.store.write_table(key, poses, SFM_POSES)}

    def read_sfm_poses(self, track_id: int) -> pd.DataFrame | None:
        key = self.sfm_key(track_id)
        return self.store.read_table(key, SFM_POSES) if self.store.exists(key) else None

    def delete_fragment_outputs(self, track_id: int, *, keep: Iterable[str] = ()) -> None:
        """Remove a fragment's mesh, track rows and SfM poses that are not in ``keep`` (left by
        an earlier run whose results this run does not reproduce)."""
        kept = set(keep)
        for key in (
            self.keys.mesh(int(track_id)),
            self._centred_key(track_id),
            self.sfm_key(track_id),
        ):
            if key not in kept:
                self.store.delete(key)

    # -- export ----------------------------------------------------------------------------

    def write_fragments(self, fragments: pd.DataFrame) -> Outputs:
        key = self.keys.fragments
        return {key: self.store.write_table(key, fragments, FRAGMENTS)}

    def read_fragments(self) -> pd.DataFrame:
        return self.store.read_table(self.keys.fragments, FRAGMENTS)

    def write_tracks(self, tracks: pd.DataFrame) -> Outputs:
        key = self.keys.tracks
        return {key: self.store.write_table(key, tracks, TRACKS)}

    def read_tracks(self) -> pd.DataFrame:
        if not self.store.exists(self.keys.tracks):
            return empty(TRACKS)
        return self.store.read_table(self.keys.tracks, TRACKS)

    def write_scene(self, glb: bytes) -> Outputs:
        """Every fragment's mesh in one animated glTF scene (``scene.glb``)."""
        key = f"{self.experiment_id}/scene.glb"
        return {key: self.store.write_bytes(key, glb)}

    def write_report(self, markdown: str) -> Outputs:
        key = self.keys.report
        return {key: self.store.write_text(key, markdown)}

    def write_html_report(self, document: str) -> Outputs:
        """The experiment's HTML report (``report.html``, beside ``report.md``)."""
        key = f"{self.experiment_id}/report.html"
        return {key: self.store.write_text(key, document)}
