"""``fragtrack export STORE --format FORMAT``: a store's results in the field's file formats.

Per experiment: CSV of every table, DLTdv8/Argus point files, COCO instance segmentation of
the detections, a COLMAP text model of the rig, or the fragment meshes as OBJ, PLY or STL
(``all``: each of them). Files go to ``--out`` (default ``STORE/exports/<format>/``), one
folder per experiment, each written atomically. A file that cannot be made is reported with
its experiment and name, the others are still written, and the exit code is then 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fragtrack.errors import InputError
from fragtrack.exports.experiment import FORMATS, experiment_files
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.io.manifest import experiments_in_store
from fragtrack.io.store import ArtifactStore

NAME = "export"
HELP = "write a store's tables, tracks, detections, rig and meshes in other tools' formats"
EXIT_SOME_FAILED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", help="artifact store of a run (folder or fsspec URL)")
    parser.add_argument(
        "--format", required=True, choices=[*FORMATS, "all"], help="what to write ('all': each)"
    )
    parser.add_argument(
        "--experiment",
        action="append",
        default=None,
        metavar="ID",
        help="only this experiment (repeatable; default: every experiment in the store)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="output folder (default STORE/exports/<format>/)"
    )


def _experiments(store: ArtifactStore, wanted: list[str] | None) -> list[str]:
    found = experiments_in_store(store)
    if not found:
        raise InputError("holds no experiment (no manifest entries)", path=store.url)
    if not wanted:
        return found
    unknown = [experiment_id for experiment_id in wanted if experiment_id not in found]
    if unknown:
        raise InputError(f"has no experiment {unknown}", path=store.url, expected=str(found))
    return list(dict.fromkeys(wanted))


def _out_folder(store: ArtifactStore, out: Path | None, file_format: str, several: bool) -> Path:
    if out is not None:
        return out / file_format if several else out
    if not store.local:
        raise InputError("is not a local folder", path=store.url, expected="--out FOLDER")
    return Path(store.root) / "exports" / file_format


def run(args: argparse.Namespace) -> int:
    store = ArtifactStore(args.store, create=False)
    experiment_ids = _experiments(store, args.experiment)
    formats = FORMATS if args.format == "all" else (args.format,)
    failed = 0
    for file_format in formats:
        folder = _out_folder(store, args.out, file_format, len(formats) > 1)
        for experiment_id in experiment_ids:
            made = experiment_files(store, experiment_id, file_format)
            for name, data in sorted(made.files.items()):
                try:
                    write_bytes_atomic(folder / experiment_id / name, data)
                except OSError as exc:
                    made.failures[name] = f"cannot be written: {exc}"
            written = len(made.files) - sum(name in made.files for name in made.failures)
            print(f"{file_format} {experiment_id}: {written} file(s) in {folder / experiment_id}")
            for name, why in sorted(made.failures.items()):
                failed += 1
                print(f"fragtrack export: {experiment_id}: {name}: {why}", file=sys.stderr)
    return EXIT_SOME_FAILED if failed else 0
