"""Dashboard artifacts: progress bars, tables and markdown summaries in the Prefect UI.

Artifact keys may hold only lowercase letters, digits and dashes; :func:`artifact_key` makes
one from any parts (an experiment id, a stage). Keyed artifacts are versioned by Prefect: each
run adds a version under the same key, which the UI's Artifacts page lists.
"""

from __future__ import annotations

import base64
import logging
import math
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from uuid import UUID

import pandas as pd
from prefect.artifacts import (
    create_link_artifact,
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)

from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.manifest import Manifest, read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.report.thumbnails import key_plots
from fragtrack.schema import FRAGMENTS
from fragtrack.steps.experiment import ExperimentResult


def _run_logger() -> logging.Logger | logging.LoggerAdapter:
    """The flow run's logger (its lines show in the Prefect UI), or this module's outside a run."""
    from prefect.exceptions import MissingContextError
    from prefect.logging import get_run_logger

    try:
        return get_run_logger()
    except MissingContextError:
        return logging.getLogger(__name__)


UNITS = {
    "mm3": "mm³",
    "mm2": "mm²",
    "mm_s2": "mm/s²",
    "mm_s": "mm/s",
    "mm": "mm",
    "g_cm3": "g/cm³",
    "g": "g",
    "j": "J",
    "rad_s": "rad/s",
    "s": "s",
    "px": "px",
}
"""Column-name unit suffixes (:mod:`fragtrack.schema`) and how a header writes them."""
SIGNIFICANT_DIGITS = 4
DASHBOARD_LEFT_OUT = ("experiment_id", "prior_version")
"""FRAGMENTS columns the dashboard table leaves out (the same in every row)."""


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


def header(name: str) -> str:
    """A column name as a header with its unit: ``volume_lo_mm3`` → ``volume lo (mm³)``."""
    for suffix in sorted(UNITS, key=len, reverse=True):
        if name.endswith(f"_{suffix}"):
            return f"{name[: -len(suffix) - 1].replace('_', ' ')} ({UNITS[suffix]})"
    return name.replace("_", " ")


def rounded(value: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """A float to ``digits`` significant digits (others as they are)."""
    if isinstance(value, float) and math.isfinite(value) and value != 0.0:
        return round(value, digits - 1 - math.floor(math.log10(abs(value))))
    return value


def _cell(value: Any) -> Any:
    if value is None:
        return None
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
    if isinstance(value, float):
        return rounded(value)
    return value if isinstance(value, bool | int | str) else str(value)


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
    if manifest.problems:
        lines += ["", "## Problems", "", *[f"- {_one_line(p)}" for p in manifest.problems]]
    failed = manifest.failed()
    if failed:
        lines += ["", "## Failures", ""]
        for entry in failed:
            where = (
                entry.stage if entry.fragment_id is None else f"{entry.stage} #{entry.fragment_id}"
            )
            lines.append(f"- **{where}**: {_one_line(entry.error)}")
    return "\n".join(lines) + "\n"


def fragments_table(fragments: pd.DataFrame) -> list[dict[str, Any]]:
    """The dashboard's fragments table: :data:`~fragtrack.schema.FRAGMENTS` columns in schema
    order (interval and bound included), headers with units, numbers to four digits."""
    names = [c.name for c in FRAGMENTS.columns if c.name not in DASHBOARD_LEFT_OUT]
    rows = table_rows(fragments.loc[:, names])
    return [{header(name): row[name] for name in names} for row in rows]


def store_link(store: ArtifactStore, key: str) -> str:
    """A URL of ``key`` a person can open: ``file://`` for a local store, else the store's."""
    if store.local:
        return Path(store.path(key)).resolve().as_uri()
    return store.url_of(key)


def publish_report(store: ArtifactStore, key: str, artifact: str, description: str) -> UUID:
    """A link artifact to the HTML report at store key ``key``."""
    return create_link_artifact(
        link=store_link(store, key), link_text=key, key=artifact, description=description
    )


def plots_markdown(title: str, plots: Mapping[str, bytes]) -> str:
    """Markdown showing PNG ``plots`` inline (data URIs: the store need not be served)."""
    lines = [f"# {title}", ""]
    for name, png in plots.items():
        data = base64.b64encode(png).decode("ascii")
        lines += [f"## {name}", "", f"![{name}](data:image/png;base64,{data})", ""]
    return "\n".join(lines)


def publish_experiment(store: ArtifactStore, result: ExperimentResult) -> dict[str, UUID]:
    """The markdown summary of an experiment run and, when this run exported them, its
    fragments, the link to its HTML report and its key plots (a failed run never
    republishes an older run's results as its own)."""
    manifest = read_manifest(store, result.experiment_id)
    published = {
        "summary": publish_markdown(
            artifact_key("experiment", result.experiment_id),
            manifest_markdown(manifest),
            f"fragtrack run of {result.experiment_id}: {manifest.status}",
        )
    }
    if result.exported:
        fragments = ExperimentStore(store, result.experiment_id).read_fragments()
        published["fragments"] = create_table_artifact(
            table=fragments_table(fragments),
            key=artifact_key("fragments", result.experiment_id),
            description=f"fragments of {result.experiment_id} ({manifest.status})",
        )
        report = f"{result.experiment_id}/report.html"
        if store.exists(report):
            published["report"] = publish_report(
                store,
                report,
                artifact_key("report", result.experiment_id),
                f"HTML report of {result.experiment_id} (opens offline from the store)",
            )
        if len(fragments):
            try:
                plots = key_plots(fragments)
            except Exception as error:  # a plot that cannot be drawn fails no experiment
                _run_logger().warning("key plots of %s not drawn: %s", result.experiment_id, error)
            else:
                published["plots"] = publish_markdown(
                    artifact_key("plots", result.experiment_id),
                    plots_markdown(f"Key plots of {result.experiment_id}", plots),
                    f"cumulative mass and launch speed against mass of {result.experiment_id}",
                )
    return published
