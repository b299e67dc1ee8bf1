"""The human report of one experiment's run (``report.md``)."""

from __future__ import annotations

import time
from collections.abc import Iterable

import pandas as pd

from fragtrack.io.archive import Experiment
from fragtrack.report.style import path_text


def experiment_report(
    experiment: Experiment,
    fragments: pd.DataFrame,
    problems: Iterable[str],
    durations_s: dict[str, float],
    status: str = "completed",
) -> str:
    """A human summary of one experiment's run (markdown).

    Parameters
    ----------
    experiment : Experiment
    fragments : pandas.DataFrame
        The :data:`~fragtrack.schema.FRAGMENTS` table.
    problems : iterable of str
        What the stages found wrong but worked around, and the failed fragments.
    durations_s : dict
        Seconds per stage (camera and chunk stages summed into their step).
    status : str
        The experiment's status (``completed`` or ``partial``).
    """
    lines = [
        f"# Experiment {experiment.experiment_id}",
        "",
        f"- folder: `{path_text(experiment.folder)}`",
        f"- frames {experiment.frame_range[0]}–{experiment.frame_range[1]} at "
        f"{experiment.fps:g} fps, cameras {', '.join(experiment.camera_ids)}",
        f"- density {experiment.density_g_cm3:g} g/cm³",
        f"- status: **{status}**",
        f"- written {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
        "",
        "## Stages",
        "",
        "| stage | seconds |",
        "| --- | --- |",
        *[f"| {stage} | {seconds:.2f} |" for stage, seconds in durations_s.items()],
        "",
        "## Fragments",
        "",
        "| track | status | volume bound mm³ | volume mm³ (90 %) | mass g | speed m/s | note |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in fragments.itertuples():
        lines.append(
            f"| {row.track_id} | {row.status} | {row.volume_bound_mm3:.0f} | "
            f"{row.volume_mm3:.0f} ({row.volume_lo_mm3:.0f}–{row.volume_hi_mm3:.0f}) | "
            f"{row.mass_g:.3f} | {row.speed_mm_s / 1000:.3f} | "
            f"{_cell(row.error or getattr(row, 'rotation_note', ''))} |"
        )
    problems = list(problems)
    if problems:
        lines += ["", "## Problems", "", *[f"- {line}" for line in problems]]
    lines += [
        "",
        "Volumes: the two-view hull is an upper bound; the estimate corrects it with the shape "
        "prior and its 90 % interval. Mesh files are GLB in metres.",
        "",
        "Positions: a fragment's centre is its triangulated silhouette centroids, their "
        "displacements registered by the silhouettes' epipolar tangencies (`centre_source` in "
        "tracks.parquet). Two silhouettes do not fix where the volume lies in depth, so a "
        "fragment that does not rotate carries a constant offset from its centre of mass: "
        "3.7 % of its equivalent diameter in the median, 6.3 % at the 90th percentile, on "
        "synthetic fragments (benchmarks/RESULTS.md). Velocities and accelerations do not "
        "carry it.",
        "",
    ]
    return "\n".join(lines)


def _cell(text: str) -> str:
    """Text for a Markdown table cell: its pipes escaped, on one line."""
    return " ".join(str(text).split()).replace("|", "\\|")
