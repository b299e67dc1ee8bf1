"""``fragtrack info PATH [--json]``: what a frame source, an experiment, an archive or an
artifact store holds (for a store: each experiment's status, fragments, mass, files and run)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from fragtrack.errors import ArchiveError, FragtrackError
from fragtrack.io.archive import open_archive, open_experiment
from fragtrack.io.experiment_spec import EXPERIMENT_FILE
from fragtrack.io.frames import IMAGE_SUFFIXES, open_frame_source
from fragtrack.io.manifest import experiments_in_store, read_manifest
from fragtrack.io.store import ArtifactStore, ExperimentKeys

NAME = "info"
HELP = (
    "print what a frame source (image folder, .mraw/.cihx/.cih, video), an experiment, an "
    "archive or an artifact store holds"
)
EXIT_BROKEN = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "path",
        type=Path,
        help="frame folder, .mraw/.cihx/.cih, video, experiment, archive or artifact store",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _holds_images(folder: Path) -> bool:
    return any(
        entry.suffix.lower() in IMAGE_SUFFIXES and not entry.name.startswith(".")
        for entry in folder.iterdir()
    )


def _is_store(folder: Path) -> bool:
    """Whether ``folder`` is an artifact store: an experiment folder in it has manifest entries."""
    return any(
        (child / "manifest").is_dir() and not (child / EXPERIMENT_FILE).exists()
        for child in folder.iterdir()
        if child.is_dir() and not child.name.startswith(".")
    )


def _stored_experiment(store: ArtifactStore, experiment_id: str) -> dict[str, Any]:
    """One experiment of a store: status, fragments, mass, files and when it ran."""
    keys = ExperimentKeys(experiment_id)
    manifest = read_manifest(store, experiment_id)
    run = manifest.entry("run")
    prefix = f"{experiment_id}/"
    stored = [key.removeprefix(prefix) for key in store.list(experiment_id)]
    files = sorted(name for name in stored if "/" not in name)
    meshes = sum(name.startswith("meshes/") and name.endswith(".glb") for name in stored)
    summary: dict[str, Any] = {
        "kind": "stored_experiment",
        "id": experiment_id,
        "status": manifest.status,
        "source": manifest.source,
        "started_at": run.started_at if run else None,
        "ended_at": run.ended_at if run else None,
        "duration_s": run.duration_s if run else None,
        "code_versions": sorted({e.code_version for e in manifest.entries if e.code_version}),
        "failed_units": [e.key for e in manifest.failed()],
        "problems": len(manifest.problems),
        "files": files,
        "meshes": meshes,
        "fragments": None,
        "fragments_ok": None,
        "total_mass_g": None,
    }
    if keys.fragments.removeprefix(prefix) in files:
        fragments = store.read_table(keys.fragments)
        mass = fragments["mass_g"].to_numpy(dtype=np.float64)
        summary.update(
            fragments=len(fragments),
            fragments_ok=int((fragments["status"] == "ok").sum()),
            fragments_by_status=fragments["status"].value_counts().sort_index().to_dict(),
            total_mass_g=float(np.nansum(mass)) if np.isfinite(mass).any() else None,
        )
    return summary


def describe_store(path: Path) -> dict[str, Any]:
    """The summary of an artifact store; an experiment that cannot be read is listed with
    its error."""
    store = ArtifactStore(path, create=False)
    experiments = []
    for experiment_id in experiments_in_store(store):
        try:
            experiments.append(_stored_experiment(store, experiment_id))
        except FragtrackError as exc:
            experiments.append(
                {"kind": "stored_experiment", "id": experiment_id, "error": str(exc)}
            )
    return {"kind": "store", "path": str(path), "experiments": experiments}


def describe_path(path: Path) -> dict[str, Any]:
    """The summary of whatever ``path`` is (a frame source, an experiment, an archive or an
    artifact store).

    Experiments are opened without requiring a calibration: ``calibrated`` says whether they
    have one. In an archive, an experiment that cannot be opened is listed with its error.
    """
    if (path.is_file() and path.name == EXPERIMENT_FILE) or (path / EXPERIMENT_FILE).is_file():
        return open_experiment(path, require_calibration=False).describe()
    if path.is_file() or not path.exists():
        return open_frame_source(path).describe()
    if _holds_images(path):
        return open_frame_source(path).describe()
    if _is_store(path):
        return describe_store(path)
    entries = open_archive(path, require_calibration=False)
    if not entries:
        raise ArchiveError(
            "is neither a frame source nor an experiment, and holds no experiment",
            path=path,
            expected=f"image files, a folder with {EXPERIMENT_FILE}, or an archive of them",
        )
    experiments = [
        entry.experiment.describe()
        if entry.experiment is not None
        else {"kind": "experiment", "path": str(entry.folder), "error": str(entry.error)}
        for entry in entries
    ]
    return {"kind": "archive", "path": str(path), "experiments": experiments}


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        shown = ", ".join(str(item) for item in value[:10])
        return (shown + (f", … ({len(value)})" if len(value) > 10 else "")) or "none"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(row[column]) for row in rows) for column in range(len(rows[0]))]
    return [
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]


_SOURCE_FIELDS = (
    "kind",
    "path",
    "header",
    "frames",
    "first_frame",
    "last_frame",
    "width",
    "height",
    "bit_depth",
    "stored_bit_depth",
    "dtype",
    "fps",
    "exposure_s",
    "camera",
    "recorded_frames",
    "first_file",
    "last_file",
    "missing_frames",
)
_CAMERA_COLUMNS = ("id", "kind", "frames", "width", "height", "bit_depth", "stored_bit_depth")


def _source_lines(summary: dict[str, Any]) -> list[str]:
    rows = [[f"{key}:", _fmt(summary[key])] for key in _SOURCE_FIELDS if key in summary]
    return _table(rows)


def _experiment_lines(summary: dict[str, Any]) -> list[str]:
    if "error" in summary:
        return [f"experiment {summary['path']}: ERROR {summary['error']}"]
    first, last = summary["frame_range"]
    lines = [
        f"experiment {summary['id']}  ({summary['path']})",
        f"  fps {_fmt(summary['fps'])}, exposure {_fmt(summary['exposure_s'])} s, density "
        f"{_fmt(summary['density_g_cm3'])} g/cm3, frames {first} … {last} ({summary['frames']})",
        f"  calibrated: {'yes' if summary['calibrated'] else 'no'}"
        + (f" ({summary['calibration']})" if summary["calibration"] else ""),
    ]
    if summary["notes"]:
        lines.append(f"  notes: {summary['notes']}")
    rows = [[*_CAMERA_COLUMNS, "background", "board", "spheres", "path"]]
    for camera in summary["cameras"]:
        rows.append(
            [_fmt(camera[key]) for key in _CAMERA_COLUMNS]
            + [
                _fmt(camera["background_frames"]),
                _fmt(camera["board_images"]),
                _fmt(camera["sphere_images"]),
                camera["path"],
            ]
        )
    lines += ["  " + line for line in _table(rows)]
    if summary["ground_truth"]:
        lines.append(f"  ground truth: {summary['ground_truth']}")
    return lines


def _stored_lines(summary: dict[str, Any]) -> list[str]:
    if "error" in summary:
        return [f"experiment {summary['id']}: ERROR {summary['error']}"]
    if summary["fragments"] is None:
        fragments = "no fragments table"
    else:
        statuses = ", ".join(f"{n} {s}" for s, n in summary["fragments_by_status"].items())
        fragments = f"{summary['fragments']} fragment(s)" + (f" ({statuses})" if statuses else "")
    mass = summary["total_mass_g"]
    lines = [
        f"experiment {summary['id']}  {summary['status']}  {fragments}, total mass "
        + ("-" if mass is None else f"{mass:.4g} g"),
        f"  run {_fmt(summary['started_at'])} … {_fmt(summary['ended_at'])}"
        + (f" ({summary['duration_s']:.1f} s)" if summary["duration_s"] is not None else "")
        + f", code {_fmt(summary['code_versions'])}, source {_fmt(summary['source'])}",
        f"  files: {_fmt(summary['files'])}; {summary['meshes']} mesh(es) in meshes/",
    ]
    if summary["failed_units"]:
        lines.append(f"  failed: {_fmt(summary['failed_units'])}")
    if summary["problems"]:
        lines.append(f"  problems: {summary['problems']} (see report.md)")
    return lines


def format_summary(summary: dict[str, Any]) -> str:
    """The human-readable form of :func:`describe_path`'s summary."""
    if summary["kind"] == "store":
        lines = [f"store {summary['path']}: {len(summary['experiments'])} experiment(s)"]
        for experiment in summary["experiments"]:
            lines += _stored_lines(experiment)
        return "\n".join(lines)
    if summary["kind"] == "archive":
        lines = [f"archive {summary['path']}: {len(summary['experiments'])} experiment(s)"]
        for experiment in summary["experiments"]:
            lines += _experiment_lines(experiment)
        return "\n".join(lines)
    if summary["kind"] == "experiment":
        return "\n".join(_experiment_lines(summary))
    return "\n".join(_source_lines(summary))


def run(args: argparse.Namespace) -> int:
    summary = describe_path(Path(args.path))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    broken = summary["kind"] in ("archive", "store") and any(
        "error" in experiment for experiment in summary["experiments"]
    )
    return EXIT_BROKEN if broken else 0
