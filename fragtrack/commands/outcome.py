"""What ``fragtrack run`` and ``fragtrack rerun`` print at the end, and their exit codes.

Exit codes: 0 every experiment completed; 3 some fragments failed (their experiments are
``partial``, everything else is stored); 1 an experiment failed (or nothing could run);
2 bad input or settings before any experiment ran.
"""

from __future__ import annotations

from typing import Any

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_PARTIAL = 3


def result_lines(outcome: dict[str, Any]) -> list[str]:
    """One line per experiment, then the counts."""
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
    counts = f"{outcome['completed']} of {outcome['experiments']} experiments completed"
    if outcome["partial"]:
        counts += f", {outcome['partial']} partial"
    if outcome["failed"]:
        counts += f", {outcome['failed']} failed"
    lines.append(f"{counts}; results: {outcome['store']}")
    return lines


def exit_code(outcome: dict[str, Any]) -> int:
    """:data:`EXIT_FAILED` if an experiment failed, :data:`EXIT_PARTIAL` if one is partial."""
    if outcome["failed"]:
        return EXIT_FAILED
    return EXIT_PARTIAL if outcome["partial"] else EXIT_OK
