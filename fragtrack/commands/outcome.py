"""What ``fragtrack run`` and ``fragtrack rerun`` print at the end, and their exit codes.

Exit codes: 0 every experiment completed; 3 some fragments failed (their experiments are
``partial``, everything else is stored); 1 an experiment failed (or nothing could run);
2 bad input or settings before any experiment ran.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from tqdm import tqdm

from fragtrack.config import PipelineConfig
from fragtrack.errors import FragtrackError
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import in_process_runner, run_archive, summary, write_report
from fragtrack.steps.experiment import ExperimentJob, ExperimentResult

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_PARTIAL = 3


def result_lines(outcome: dict[str, Any], store: ArtifactStore | None = None) -> list[str]:
    """One line per experiment (and, with ``store``, one per failed fragment, from its
    manifest), then the counts."""
    lines = []
    for row in outcome["results"]:
        line = f"{row['experiment_id']}: {row['status']}"
        if row.get("cached"):
            line += " (cached)"
        if row.get("failed_fragments"):
            line += f": {row['failed_fragments']} fragment(s) failed (see its manifest.json)"
        if row.get("error"):
            line += f": {row['error']}"
        lines.append(line)
        if row.get("failed_fragments") and store is not None:
            lines.extend(_fragment_lines(store, row["experiment_id"]))
    counts = f"{outcome['completed']} of {outcome['experiments']} experiments completed"
    if outcome["partial"]:
        counts += f", {outcome['partial']} partial"
    if outcome["failed"]:
        counts += f", {outcome['failed']} failed"
    lines.append(f"{counts}; results: {outcome['store']}")
    return lines


def _fragment_lines(store: ArtifactStore, experiment_id: str) -> list[str]:
    """``  fragment N failed: error`` for each failed fragment entry (its first line)."""
    try:
        entries = read_manifest(store, experiment_id).fragments()
    except FragtrackError:  # the summary line says where to look
        return []
    return [
        f"  fragment {entry.fragment_id} failed ({entry.stage}): "
        f"{str(entry.error or 'failed').splitlines()[0]}"
        for entry in sorted(entries, key=lambda e: (e.fragment_id, e.stage))
        if entry.status == "failed"
    ]


def exit_code(outcome: dict[str, Any]) -> int:
    """:data:`EXIT_FAILED` if an experiment failed, :data:`EXIT_PARTIAL` if one is partial."""
    if outcome["failed"]:
        return EXIT_FAILED
    return EXIT_PARTIAL if outcome["partial"] else EXIT_OK


def run_here(
    jobs: Sequence[ExperimentJob],
    refused: Sequence[ExperimentResult],
    store: ArtifactStore,
    settings: PipelineConfig,
    *,
    archive: str | None,
    quiet: bool,
    fresh: dict[str, ExperimentResult] | None = None,
) -> dict[str, Any]:
    """Run the jobs in this process with a bar over the experiments; the summary."""
    with tqdm(
        total=len(jobs), unit="experiment", desc="experiments", file=sys.stderr, disable=quiet
    ) as bar:
        results = run_archive(
            jobs,
            store,
            settings,
            in_process_runner(store, quiet=quiet),
            on_result=lambda _: bar.update(1),
            fresh=fresh,
        )
    outcome = summary(archive, store.url, [*results, *refused])
    write_report(store, outcome)
    return outcome
