"""Experiment archives (docs/archive.md): the writer used by ``fragtrack synth`` and the reader.

An archive is a folder whose sub-folders (at any depth) holding an ``experiment.yaml`` are
experiments. This module writes the pieces of an experiment (its ``experiment.yaml`` and frames)
and opens experiments with every check that docs/archive.md lists; the records it returns are
in :mod:`fragtrack.io.experiment` (and importable from here).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fragtrack.errors import (
    ArchiveError,
    CalibrationFileError,
    FragtrackError,
    FrameReadError,
    InputError,
)
from fragtrack.io.atomic import atomic_path
from fragtrack.io.experiment import (
    BoardSpec,
    Experiment,
    ExperimentCamera,
    SphereTargetSpec,
    TargetsSpec,
)
from fragtrack.io.experiment_spec import (
    DEFAULT_GRAVITY_RIG_MM_S2,
    EXPERIMENT_FILE,
    EXPERIMENT_SCHEMA_VERSION,
    check_experiment_mapping,
    check_gravity,
    check_positive_number,
    normalise,
)
from fragtrack.io.frames import FrameSource, open_frame_source
from fragtrack.io.rigfile import read_rig
from fragtrack.io.yamlfile import read_yaml_mapping, write_yaml
from fragtrack.records import Camera, Rig

__all__ = [
    "ArchiveEntry",
    "BoardSpec",
    "Experiment",
    "ExperimentCamera",
    "ExperimentLayout",
    "SphereTargetSpec",
    "TargetsSpec",
    "discover_experiments",
    "experiment_layout",
    "open_archive",
    "open_experiment",
    "read_sphere_layout",
    "write_experiment_yaml",
    "write_frame",
]

PNG_COMPRESSION = 1
PNG_STRATEGY = cv2.IMWRITE_PNG_STRATEGY_RLE
WRITABLE_FRAME_SUFFIXES = (".png", ".tif", ".tiff")


@dataclass(frozen=True)
class ExperimentLayout:
    """The recommended paths of one camera's files, relative to the experiment folder.

    ``root`` is the experiment folder; :meth:`at` turns a relative path into an absolute one.
    ``experiment.yaml`` is the only fixed name; these are what ``fragtrack synth`` writes.
    """

    root: Path
    experiment_yaml: Path
    rig: Path
    frames: Path
    background: Path
    board: Path
    spheres: Path
    sphere_layout: Path
    ground_truth: Path
    masks: Path

    def at(self, relative: str | os.PathLike[str]) -> Path:
        """The absolute path of ``relative`` (a path relative to the experiment folder)."""
        return self.root / Path(relative)


def experiment_layout(folder: str | os.PathLike[str], camera_id: str) -> ExperimentLayout:
    """The recommended layout of camera ``camera_id``'s files in experiment ``folder``.

    Parameters
    ----------
    folder : path
        The experiment folder.
    camera_id : str
        The camera's id (a folder name: no path separators).
    """
    if not isinstance(camera_id, str) or not camera_id or "/" in camera_id or "\\" in camera_id:
        raise ArchiveError(f"is {camera_id!r}", field="camera_id", expected="a folder name")
    camera = Path("cameras") / camera_id
    return ExperimentLayout(
        root=Path(folder),
        experiment_yaml=Path(EXPERIMENT_FILE),
        rig=Path("rig.yaml"),
        frames=camera / "frames",
        background=camera / "background",
        board=camera / "targets" / "board",
        spheres=camera / "targets" / "spheres",
        sphere_layout=Path("targets") / "spheres.yaml",
        ground_truth=Path("ground_truth"),
        masks=Path("ground_truth") / "masks" / camera_id,
    )


def write_experiment_yaml(folder: str | os.PathLike[str], data: dict[str, Any]) -> Path:
    """Check ``data`` like the reader does (except file existence) and write ``experiment.yaml``.

    Parameters
    ----------
    folder : path
        The experiment folder (created if missing).
    data : dict
        The mapping of docs/archive.md. Paths (``pathlib.Path``), tuples and numpy scalars are
        turned into plain YAML values; ``schema_version`` is added when missing.

    Returns
    -------
    Path
        The written ``experiment.yaml``.
    """
    if not isinstance(data, dict):
        raise ArchiveError(f"is {type(data).__name__}", field="data", expected="a mapping")
    path = Path(folder) / EXPERIMENT_FILE
    plain = normalise(data)
    if "schema_version" not in plain:
        plain = {"schema_version": EXPERIMENT_SCHEMA_VERSION, **plain}
    check_experiment_mapping(plain, path)
    write_yaml(path, plain)
    return path


def write_frame(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write one grey frame atomically: PNG (or TIFF by suffix), 8 or 16 bit by dtype.

    Parameters
    ----------
    path : path
        Target file, ending in ``.png`` (zlib level 1, run-length strategy: fast) or
        ``.tif``/``.tiff`` (OpenCV's default, LZW).
    image : (H, W) ndarray of uint8 or uint16
        The frame; uint8 gives an 8-bit file, uint16 a 16-bit one.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITABLE_FRAME_SUFFIXES:
        raise ArchiveError(
            f"has suffix {path.suffix!r}", path=path, field="path", expected=".png, .tif or .tiff"
        )
    if (
        not isinstance(image, np.ndarray)
        or image.ndim != 2
        or image.dtype
        not in (
            np.uint8,
            np.uint16,
        )
    ):
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ArchiveError(
            f"has shape {shape} and dtype {dtype}",
            path=path,
            field="image",
            expected="a (H, W) uint8 or uint16 array",
        )
    # zlib level 1 with the run-length strategy: on noisy 16-bit frames 1.5x faster than the
    # default strategy and 4 % smaller; flat images (masks) still shrink to a few kB
    # (benchmarks/bench_frame_io.py, RESULTS.md).
    params = (
        [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION, cv2.IMWRITE_PNG_STRATEGY, PNG_STRATEGY]
        if suffix == ".png"
        else []
    )
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image), params):
            raise ArchiveError("could not be written", path=path, field="image")
    return path


# -- reading ---------------------------------------------------------------------------------

CALIBRATION_IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
SPHERE_LAYOUT_KEYS = ("diameter_mm", "centres_mm")
GROUND_TRUTH_DIR = "ground_truth"


def _rewrap(exc: InputError, yaml_path: Path, key: str) -> InputError:
    """The same kind of error, naming ``experiment.yaml`` and ``key`` before the original."""
    return type(exc)(str(exc), path=yaml_path, field=key)


def _resolve(folder: Path, relative: str) -> Path:
    """``relative`` below ``folder`` (or as given when absolute), normalised, links kept."""
    return Path(os.path.normpath(folder / relative))


def _open_source(
    folder: Path,
    yaml_path: Path,
    key: str,
    relative: str,
    first_frame: int | None,
    bit_depth: int | None,
) -> FrameSource:
    path = _resolve(folder, relative)
    if not path.exists():
        raise ArchiveError(f"{path} not found", path=yaml_path, field=key)
    try:
        source = open_frame_source(path, first_frame=first_frame, bit_depth=bit_depth)
        first = source.read(source.first_frame)
    except (ArchiveError, FrameReadError) as exc:
        raise _rewrap(exc, yaml_path, key) from exc
    if int(first.max(initial=0)) >= 2**source.bit_depth:
        raise ArchiveError(
            f"{source.frame_path(source.first_frame)}: frame {source.first_frame} holds the value "
            f"{int(first.max())}, more than {source.bit_depth} bits",
            path=yaml_path,
            field=key,
            expected=f"values below {2**source.bit_depth} (check 'bit_depth')",
        )
    return source


def _image_list(folder: Path, yaml_path: Path, key: str, relative: str) -> tuple[Path, ...]:
    path = _resolve(folder, relative)
    if not path.is_dir():
        raise ArchiveError(f"{path} is not a folder", path=yaml_path, field=key)
    files = tuple(
        sorted(
            entry
            for entry in path.iterdir()
            if entry.is_file()
            and not entry.name.startswith(".")
            and entry.suffix.lower() in CALIBRATION_IMAGE_SUFFIXES
        )
    )
    if not files:
        raise ArchiveError(
            f"{path} holds no images",
            path=yaml_path,
            field=key,
            expected=f"files ending in {', '.join(CALIBRATION_IMAGE_SUFFIXES)}",
        )
    return files


def read_sphere_layout(path: str | os.PathLike[str]) -> tuple[float | None, np.ndarray]:
    """Read a sphere layout file: ``(diameter_mm or None, centres_mm (N, 3))``."""
    path = Path(path)
    data = read_yaml_mapping(path, ArchiveError)
    unknown = sorted(str(key) for key in data if key not in SPHERE_LAYOUT_KEYS)
    if unknown:
        raise ArchiveError(
            f"unknown keys {unknown}", path=path, field=unknown[0], expected=str(SPHERE_LAYOUT_KEYS)
        )
    if "centres_mm" not in data:
        raise ArchiveError("is missing (required)", path=path, field="centres_mm")
    try:
        centres = np.array(data["centres_mm"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ArchiveError(
            "is not a list of numbers", path=path, field="centres_mm", expected="[[x, y, z], ...]"
        ) from exc
    if centres.ndim != 2 or centres.shape[1] != 3 or len(centres) == 0:
        raise ArchiveError(
            f"has shape {centres.shape}", path=path, field="centres_mm", expected="[[x, y, z], ...]"
        )
    if not np.all(np.isfinite(centres)):
        raise ArchiveError("holds NaN or infinity", path=path, field="centres_mm")
    centres.setflags(write=False)
    diameter = None
    if "diameter_mm" in data:
        diameter = check_positive_number(data["diameter_mm"], path, "diameter_mm")
    return diameter, centres


def _targets(data: dict[str, Any], folder: Path, yaml_path: Path) -> TargetsSpec:
    targets = data.get("targets", {})
    board = None
    if "board" in targets:
        entry = targets["board"]
        try:
            board = BoardSpec(
                pattern=entry["pattern"],
                cols=int(entry["cols"]),
                rows=int(entry["rows"]),
                square_mm=float(entry["square_mm"]),
                marker_mm=None if "marker_mm" not in entry else float(entry["marker_mm"]),
                dictionary=entry.get("dictionary"),
            )
        except InputError as exc:
            raise ArchiveError(
                exc.message,
                path=yaml_path,
                field=f"targets.board.{exc.field}",
                expected=exc.expected,
            ) from exc
    spheres = None
    if "spheres" in targets:
        entry = targets["spheres"]
        diameter = float(entry["diameter_mm"])
        layout_path = centres = None
        if "layout" in entry:
            layout_path = _resolve(folder, entry["layout"])
            if not layout_path.is_file():
                raise ArchiveError(
                    f"{layout_path} not found", path=yaml_path, field="targets.spheres.layout"
                )
            layout_diameter, centres = read_sphere_layout(layout_path)
            if layout_diameter is not None and abs(layout_diameter - diameter) > 1e-9 * diameter:
                raise ArchiveError(
                    f"is {diameter} but {layout_path} says {layout_diameter}",
                    path=yaml_path,
                    field="targets.spheres.diameter_mm",
                    expected="the same diameter in both files",
                )
        spheres = SphereTargetSpec(diameter, layout_path, centres)
    return TargetsSpec(board=board, spheres=spheres)


def _check_same_recording(
    sources: list[FrameSource], yaml_path: Path, fps: float, *, ranged: bool
) -> None:
    """Cameras of one recording; with ``frame_range`` set (``ranged``) each camera only has
    to hold that range (:func:`_frame_range`), e.g. when one camera stopped a frame early."""
    reference = sources[0]
    for index, source in enumerate(sources):
        key = f"cameras[{index}].frames"
        if index and not ranged and source.n_frames != reference.n_frames:
            raise ArchiveError(
                f"{source.path} holds {source.n_frames} frames (frames {source.first_frame} … "
                f"{source.last_frame}) but camera 0 ({reference.path}) holds "
                f"{reference.n_frames} ({reference.first_frame} … {reference.last_frame})",
                path=yaml_path,
                field=key,
                expected="the same frames in every camera, or a 'frame_range' that every "
                "camera holds",
            )
        if index and not ranged and source.first_frame != reference.first_frame:
            raise ArchiveError(
                f"{source.path} starts at frame {source.first_frame} but camera 0 starts at "
                f"{reference.first_frame}",
                path=yaml_path,
                field=key,
                expected="the same frame numbers in every camera (set 'first_frame')",
            )
        if source.kind == "mraw" and source.fps is not None and abs(source.fps - fps) > 1e-6 * fps:
            raise ArchiveError(
                f"is {fps} but the header of {source.path} says {source.fps}",
                path=yaml_path,
                field="fps",
                expected="the recorded frame rate",
            )


def _frame_range(
    data: dict[str, Any], source: FrameSource, yaml_path: Path, camera_key: str = ""
) -> tuple[int, int]:
    if "frame_range" not in data:
        return source.first_frame, source.last_frame
    first, last = (int(value) for value in data["frame_range"])
    if first < source.first_frame or last > source.last_frame:
        holder = f"{camera_key} ({source.path})" if camera_key else "the recording"
        raise ArchiveError(
            f"is [{first}, {last}] but {holder} holds frames {source.first_frame} … "
            f"{source.last_frame}",
            path=yaml_path,
            field="frame_range",
            expected="a range inside every camera's recording",
        )
    return first, last


def _calibration(
    data: dict[str, Any],
    folder: Path,
    yaml_path: Path,
    sources: list[FrameSource],
    require: bool,
) -> tuple[Rig | None, Path | None, list[Path | None]]:
    shared = None if "calibration" not in data else _resolve(folder, data["calibration"])
    paths: list[Path | None] = []
    cameras: list[Camera] = []
    rigs: dict[Path, Rig] = {}
    complete = True
    for index, (entry, source) in enumerate(zip(data["cameras"], sources, strict=True)):
        key = f"cameras[{index}].calibration" if "calibration" in entry else "calibration"
        path = _resolve(folder, entry["calibration"]) if "calibration" in entry else shared
        paths.append(path)
        if path is None or not path.is_file():
            complete = False
            if not require:
                continue
            if path is None:
                raise ArchiveError(
                    f"camera {entry['id']!r} has no calibration",
                    path=yaml_path,
                    field=f"cameras[{index}].calibration",
                    expected="'calibration' in experiment.yaml or in the camera's entry",
                )
            raise ArchiveError(f"calibration file {path} not found", path=yaml_path, field=key)
        if path not in rigs:
            rigs[path] = read_rig(path)
        rig = rigs[path]
        if entry["id"] not in rig.camera_ids:
            raise CalibrationFileError(
                f"holds no camera {entry['id']!r} (needed by {yaml_path}, cameras[{index}])",
                path=path,
                field="cameras",
                expected=f"a camera with id {entry['id']!r}; it holds {list(rig.camera_ids)}",
            )
        camera = rig.camera(entry["id"])
        if (camera.width, camera.height) != (source.width, source.height):
            slot = rig.camera_ids.index(camera.camera_id)
            raise CalibrationFileError(
                f"camera {camera.camera_id!r} is {camera.width}x{camera.height} but its frames "
                f"({source.path}) are {source.width}x{source.height}",
                path=path,
                field=f"cameras[{slot}].width/height",
                expected="the image size of the frames",
            )
        cameras.append(camera)
    if not complete:
        return None, shared, paths
    names = {rig.frame_name for rig in rigs.values()}
    if len(names) > 1:
        raise CalibrationFileError(
            f"the cameras' rig files name different rig frames {sorted(names)}",
            path=yaml_path,
            field="cameras[].calibration",
            expected="one rig frame for all cameras",
        )
    return Rig(cameras=tuple(cameras), frame_name=names.pop()), shared, paths


def _yaml_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if path.is_file():
        if path.name != EXPERIMENT_FILE:
            raise ArchiveError(
                "is a file but not an experiment description",
                path=path,
                expected=f"an experiment folder or its {EXPERIMENT_FILE}",
            )
        return path
    if not path.is_dir():
        raise ArchiveError("experiment folder not found", path=path)
    yaml_path = path / EXPERIMENT_FILE
    if not yaml_path.is_file():
        raise ArchiveError(
            f"holds no {EXPERIMENT_FILE}", path=path, expected="an experiment folder"
        )
    return yaml_path


def open_experiment(
    path: str | os.PathLike[str], *, require_calibration: bool = True
) -> Experiment:
    """Open and check one experiment (see docs/archive.md for the format and every check).

    Parameters
    ----------
    path : path
        The experiment folder or its ``experiment.yaml``.
    require_calibration : bool
        When True (default) every camera needs a calibration file that exists; when False a
        missing calibration leaves ``rig`` None (``fragtrack calibrate rig`` makes one). A
        calibration file that exists is always read and checked.

    Returns
    -------
    Experiment
        Headers and file lists only; frames are read when asked for.

    Raises
    ------
    ArchiveError, FrameReadError, CalibrationFileError
        Naming the file and the key that is wrong and what was expected.
    """
    yaml_path = _yaml_path(path)
    folder = yaml_path.parent.resolve()
    yaml_path = folder / EXPERIMENT_FILE
    data = check_experiment_mapping(read_yaml_mapping(yaml_path, ArchiveError), yaml_path)
    sources: list[FrameSource] = []
    for index, entry in enumerate(data["cameras"]):
        sources.append(
            _open_source(
                folder,
                yaml_path,
                f"cameras[{index}].frames",
                entry["frames"],
                entry.get("first_frame"),
                entry.get("bit_depth"),
            )
        )
    fps = float(data["fps"])
    _check_same_recording(sources, yaml_path, fps, ranged="frame_range" in data)
    frame_range = _frame_range(data, sources[0], yaml_path)
    for index, source in enumerate(sources[1:], start=1):
        _frame_range(data, source, yaml_path, f"cameras[{index}].frames")
    cameras_extra = []
    for index, (entry, source) in enumerate(zip(data["cameras"], sources, strict=True)):
        background = None
        if "background" in entry:
            key = f"cameras[{index}].background"
            background = _open_source(
                folder, yaml_path, key, entry["background"], None, source.bit_depth
            )
            if (background.width, background.height, background.dtype) != (
                source.width,
                source.height,
                source.dtype,
            ):
                raise ArchiveError(
                    f"{background.path} is {background.width}x{background.height} "
                    f"{background.dtype} but the frames are {source.width}x{source.height} "
                    f"{source.dtype}",
                    path=yaml_path,
                    field=key,
                    expected="background frames like the camera's frames",
                )
        boards = spheres = ()
        if "board_images" in entry:
            key = f"cameras[{index}].board_images"
            boards = _image_list(folder, yaml_path, key, entry["board_images"])
        if "sphere_images" in entry:
            key = f"cameras[{index}].sphere_images"
            spheres = _image_list(folder, yaml_path, key, entry["sphere_images"])
        cameras_extra.append((background, boards, spheres))
    targets = _targets(data, folder, yaml_path)
    rig, shared, calibration_paths = _calibration(
        data, folder, yaml_path, sources, require_calibration
    )
    cameras = tuple(
        ExperimentCamera(
            camera_id=entry["id"],
            source=source,
            background=background,
            board_images=boards,
            sphere_images=spheres,
            calibration_path=calibration_path,
        )
        for entry, source, (background, boards, spheres), calibration_path in zip(
            data["cameras"], sources, cameras_extra, calibration_paths, strict=True
        )
    )
    ground_truth = folder / GROUND_TRUTH_DIR
    return Experiment(
        experiment_id=data["id"],
        folder=folder,
        yaml_path=yaml_path,
        fps=fps,
        exposure_s=None if "exposure_s" not in data else float(data["exposure_s"]),
        density_g_cm3=float(data["density_g_cm3"]),
        gravity_rig_mm_s2=check_gravity(data["gravity_rig_mm_s2"], yaml_path)
        if "gravity_rig_mm_s2" in data
        else DEFAULT_GRAVITY_RIG_MM_S2,
        frame_range=frame_range,
        notes=data.get("notes", ""),
        cameras=cameras,
        rig=rig,
        calibration_path=shared,
        targets=targets,
        ground_truth=ground_truth if ground_truth.is_dir() else None,
    )


def discover_experiments(archive_path: str | os.PathLike[str]) -> list[Path]:
    """Every folder at or below ``archive_path`` that holds an ``experiment.yaml``, sorted.

    Hidden folders (``.name``) are not searched. Symbolic links to folders are followed (an
    archive assembled from links to experiments elsewhere), each real folder once, so a link
    loop ends.
    """
    root = Path(archive_path)
    if not root.is_dir():
        raise ArchiveError("archive folder not found", path=root)
    found = []
    seen: set[str] = set()
    for current, folders, files in os.walk(root, followlinks=True):
        real = os.path.realpath(current)
        if real in seen:
            folders[:] = []
            continue
        seen.add(real)
        folders[:] = sorted(name for name in folders if not name.startswith("."))
        if EXPERIMENT_FILE in files:
            found.append(Path(current))
    return sorted(found)


@dataclass(frozen=True, eq=False)
class ArchiveEntry:
    """One experiment folder of an archive: the opened experiment, or why it could not be."""

    folder: Path
    experiment: Experiment | None
    error: FragtrackError | None

    @property
    def ok(self) -> bool:
        return self.error is None


def open_archive(
    path: str | os.PathLike[str], *, require_calibration: bool = True
) -> list[ArchiveEntry]:
    """Open every experiment of an archive; one that fails never stops the others.

    Experiment ids must be unique in the archive: every experiment whose id another one also
    has gets an :class:`ArchiveError` instead.

    Returns
    -------
    list of ArchiveEntry
        In the order of :func:`discover_experiments`.
    """
    entries = []
    for folder in discover_experiments(path):
        try:
            experiment = open_experiment(folder, require_calibration=require_calibration)
            entries.append(ArchiveEntry(folder, experiment, None))
        except (FragtrackError, OSError) as exc:
            error = exc if isinstance(exc, FragtrackError) else ArchiveError(str(exc), path=folder)
            entries.append(ArchiveEntry(folder, None, error))
    by_id: dict[str, list[int]] = {}
    for index, entry in enumerate(entries):
        if entry.experiment is not None:
            by_id.setdefault(entry.experiment.experiment_id, []).append(index)
    for experiment_id, indices in by_id.items():
        if len(indices) < 2:
            continue
        folders = [str(entries[index].folder) for index in indices]
        for index in indices:
            entries[index] = ArchiveEntry(
                entries[index].folder,
                None,
                ArchiveError(
                    f"id {experiment_id!r} is used by several experiments: {folders}",
                    path=entries[index].folder / EXPERIMENT_FILE,
                    field="id",
                    expected="an id unique in the archive",
                ),
            )
    return entries
