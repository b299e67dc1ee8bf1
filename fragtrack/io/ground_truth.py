"""Reading the ``ground_truth/`` folder of a synthetic experiment (docs/archive.md)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from fragtrack.errors import ArchiveError
from fragtrack.io.rigfile import read_rig
from fragtrack.io.tables import read_table
from fragtrack.records import Rig
from fragtrack.schema import GT_FRAGMENTS, GT_POSES, GT_PROJECTIONS


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The truth of one synthetic experiment: its fragments, poses, projections and rig."""

    folder: Path
    fragments: pd.DataFrame
    poses: pd.DataFrame
    projections: pd.DataFrame
    rig: Rig

    def mesh_path(self, fragment_id: int) -> Path:
        """The true mesh (PLY, object frame, mm) of one fragment."""
        rows = self.fragments[self.fragments["fragment_id"] == fragment_id]
        if rows.empty:
            raise ArchiveError(f"no fragment {fragment_id}", path=self.folder / "fragments.parquet")
        return self.folder / str(rows["mesh_file"].iloc[0])


def read_ground_truth(experiment_dir: str | os.PathLike[str]) -> GroundTruth:
    """Read ``<experiment_dir>/ground_truth``; an :class:`ArchiveError` if it is missing."""
    folder = Path(experiment_dir)
    if folder.is_file():
        folder = folder.parent
    truth = folder / "ground_truth"
    if not truth.is_dir():
        raise ArchiveError(
            "has no ground_truth folder", path=folder, expected="a synthetic experiment"
        )
    return GroundTruth(
        folder=truth,
        fragments=read_table(truth / "fragments.parquet", GT_FRAGMENTS),
        poses=read_table(truth / "poses.parquet", GT_POSES),
        projections=read_table(truth / "projections.parquet", GT_PROJECTIONS),
        rig=read_rig(truth / "rig.yaml"),
    )
