"""Dashboard artifacts: progress bars, tables and markdown summaries in the Prefect UI.

Artifact keys may hold only lowercase letters, digits and dashes; :func:`artifact_key` makes
one from any parts (an experiment id, a stage). Keyed artifacts are versioned by Prefect: each
run adds a version under the same key, which the UI's Artifacts page lists.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping, Sequence
from typing import Any
from uuid import UUID

import pandas as pd
from prefect.artifacts import (
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)

from fragtrack.io.manifest import Manifest
from fragtrack.io.store import ArtifactStore

FRAGMENT_COLUMNS = (
    "track_id",
    "fragment_id",
    "status",
    "volume_bound_mm3",
    "volume_mm3",
    "volume_low_mm3",
    "volume_high_mm3",
    "mass_g",
    "speed_mm_s",
    "speed_m_s",
    "kinetic_energy_j",
    "error",
)


def artifact_key(*parts: object) -> str:
    """A valid artifact key from ``parts``: lowercase, other characters turned into dashes."""
    text = "-".join(str(part) for part in parts).lower()
    key = re.sub(r"[^a-z0-9-]+", "-", text).strip("-")
    key = re.sub(r"-{2,}", "-", key)
    if not key:
        raise ValueError(f"parts {parts!r} give an empty artifact key")
    return key


class Progress:
    """A progress artifact that follows ``done`` out of ``total`` work items.

    Updates go to the API only when the whole percentage changes and at least
    ``min_interval_s`` after the last one (the UI polls every few seconds: faster updates
    are never seen, each costs an API call); the last item's 100 % is always sent. A loop
    over thousands of items makes at most about a hundred calls, a short one two.
    """

    def __init__(
        self, key: str, total: int, description: str = "", *, min_interval_s: float = 1.0
    ) -> None:
        if total < 0:
            raise ValueError(f"total is {total}; expected a non-negative count")
        if min_interval_s < 0:
            raise ValueError(f"min_interval_s is {min_interval_s}; expected >= 0")
        self.total = total
        self.done = 0
        self.min_interval_s = min_interval_s
        self._shown = 100.0 if total == 0 else 0.0
        self._shown_at = time.monotonic()
        self.artifact_id: UUID = create_progress_artifact(
            progress=100.0 if total == 0 else 0.0, key=key, description=description or None
        )

    @property
    def percent(self) -> float:
        return 100.0 if self.total == 0 else 100.0 * min(self.done, self.total) / self.total

    def advance(self, count: int = 1) -> float:
        """Count ``count`` more items done; returns the percentage."""
        self.done += count
        percent = self.percent
        if percent == self._shown:
            return percent
        due = time.monotonic() - self._shown_at >= self.min_interval_s
        if percent >= 100.0 or (due and math.floor(percent) != math.floor(self._shown)):
            update_progress_artifact(artifact_id=self.artifact_id, progress=percent)
            self._shown = percent
            self._shown_at = time.monotonic()
        return percent


def _cell(value: Any) -> Any:
    if value is None:
        return None
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
    return value if isinstance(value, bool | int | float | str) else str(value)


def table_rows(rows: Sequence[Mapping[str, Any]] | pd.DataFrame) -> list[dict[str, Any]]:
    """Rows as JSON-ready dicts (NaN and infinities become empty cells)."""
    records = rows.to_dict(orient="records") if isinstance(rows, pd.DataFrame) else rows
    return [{str(k): _cell(v) for k, v in row.items()} for row in records]


def publish_table(
    key: str, rows: Sequence[Mapping[str, Any]] | pd.DataFrame, description: str = ""
) -> UUID:
    """A table artifact of ``rows`` under ``key``."""
    return create_table_artifact(table=table_rows(rows), key=key, description=description or None)


def publish_markdown(key: str, markdown: str, description: str = "") -> UUID:
    """A markdown artifact under ``key``."""
    return create_markdown_artifact(markdown=markdown, key=key, description=description or None)


def _seconds(value: float | None) -> str:
    return "" if value is None else f"{value:.3f}"


def _one_line(text: str | None) -> str:
    return "" if not text else text.replace("|", "\\|").replace("\n", " ")


def manifest_markdown(manifest: Manifest) -> str:
    """A markdown summary of a manifest: status, per-stage timings, fragment counts, errors."""
    lines = [
        f"# Experiment `{manifest.experiment_id}`: {manifest.status}",
        "",
        f"Source: `{manifest.source or 'unknown'}`",
        "",
        "| stage | status | duration (s) | cached key | error |",
        "| --- | --- | ---: | --- | --- |",
    ]
    for entry in manifest.stages:
        lines.append(
            f"| {entry.stage} | {entry.status} | {_seconds(entry.duration_s)} | "
            f"`{(entry.cache_key or '')[:12]}` | {_one_line(entry.error)} |"
        )
    by_stage: dict[str, dict[str, int]] = {}
    for entry in manifest.fragments():
        counts = by_stage.setdefault(entry.stage, {})
        counts[entry.status] = counts.get(entry.status, 0) + 1
    if by_stage:
        lines += [
            "",
            "| fragment stage | completed | failed | skipped |",
            "| --- | ---: | ---: | ---: |",
        ]
        for stage, counts in by_stage.items():
            lines.append(
                f"| {stage} | {counts.get('completed', 0)} | {counts.get('failed', 0)} | "
                f"{counts.get('skipped', 0)} |"
            )
    failed = manifest.failed()
    if failed:
        lines += ["", "## Failures", ""]
        for entry in failed:
            where = (
                entry.stage if entry.fragment_id is None else f"{entry.stage} #{entry.fragment_id}"
            )
            lines.append(f"- **{where}**: {_one_line(entry.error)}")
    return "\n".join(lines) + "\n"


def publish_experiment(store: ArtifactStore, manifest: Manifest) -> dict[str, UUID]:
    """The markdown summary of an experiment and, when it exists, its table of fragments."""
    published = {
        "summary": publish_markdown(
            artifact_key("experiment", manifest.experiment_id),
            manifest_markdown(manifest),
            f"fragtrack run of {manifest.experiment_id}",
        )
    }
    key = store.experiment(manifest.experiment_id).fragments
    if store.exists(key):
        frame = store.read_table(key)
        columns = [c for c in FRAGMENT_COLUMNS if c in frame.columns]
        published["fragments"] = publish_table(
            artifact_key("fragments", manifest.experiment_id),
            frame.loc[:, columns] if columns else frame,
            f"fragments of {manifest.experiment_id}",
        )
    return published
