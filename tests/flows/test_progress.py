"""Progress artifacts on a real Prefect server: throttled updates, the last always sent."""

from __future__ import annotations

import uuid

import pytest
from prefect import flow
from prefect.client.orchestration import get_client
from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterId

from tasks.artifacts import Progress

pytestmark = pytest.mark.xdist_group("prefect")


def _progress_of(artifact_id: str) -> float:
    """The progress the API holds for the artifact."""
    with get_client(sync_client=True) as client:
        (artifact,) = client.read_artifacts(
            artifact_filter=ArtifactFilter(id=ArtifactFilterId(any_=[uuid.UUID(artifact_id)]))
        )
    return float(artifact.data)


@flow
def _advance(key: str, total: int, steps: int, min_interval_s: float) -> tuple[str, float]:
    progress = Progress(key, total, "test", min_interval_s=min_interval_s)
    for _ in range(steps):
        progress.advance()
    return str(progress.artifact_id), progress.percent


def test_progress_throttled_but_complete(prefect_server):
    # updates an hour apart at most: none of the intermediate ones is sent, the 100 % is
    key = f"progress-{uuid.uuid4().hex[:8]}"
    artifact_id, percent = _advance(key, 40, 39, 3600.0)
    assert percent == pytest.approx(97.5)
    assert _progress_of(artifact_id) == 0.0
    artifact_id, percent = _advance(key, 40, 40, 3600.0)
    assert percent == 100.0
    assert _progress_of(artifact_id) == 100.0
    # no throttle: every whole percent is sent
    artifact_id, _ = _advance(key, 4, 1, 0.0)
    assert _progress_of(artifact_id) == 25.0


def test_progress_arguments():
    with pytest.raises(ValueError, match="min_interval_s"):
        Progress("progress-x", 3, min_interval_s=-1.0)
    with pytest.raises(ValueError, match="total"):
        Progress("progress-x", -1)
