"""A small real store: a synthetic experiment (2 fragments, 8 frames, 256 px) run in-process
through every stage."""

from __future__ import annotations

from pathlib import Path

from fragtrack.config import PipelineConfig
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

EXPERIMENT = "exp-000"


def make_small_store(root: Path) -> Path:
    """Synthesize the archive under ``root``, run it, return the store's folder."""
    synthesize_archive(root / "archive", small_synth(fragments=2, frames=8, size_px=256, seed=7))
    (result,) = run_archive_in_process(
        root / "archive", ArtifactStore(root / "store"), PipelineConfig()
    )
    assert result.status == "completed", result
    return root / "store"
