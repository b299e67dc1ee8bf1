"""The experiment archive: writer, reader, and every check of docs/archive.md."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fragtrack.errors import ArchiveError, CalibrationFileError, FrameReadError, InputError
from fragtrack.io.archive import (
    discover_experiments,
    experiment_layout,
    open_archive,
    open_experiment,
    write_experiment_yaml,
    write_frame,
)
from fragtrack.io.rigfile import write_rig
from fragtrack.records import Camera, Rig

N_FRAMES = 6
SIZES = {"cam0": (40, 30), "cam1": (36, 28)}  # (width, height): cameras differ on purpose


def frame_value(camera_index: int, frame: int) -> int:
    """The constant 12-bit value of a camera's frame, unique per camera and frame."""
    return 100 * (camera_index + 1) + 7 * frame


def small_rig() -> Rig:
    cameras = []
    for index, (camera_id, (width, height)) in enumerate(SIZES.items()):
        cameras.append(
            Camera(
                camera_id=camera_id,
                width=width,
                height=height,
                fx=500.0 + 50 * index,
                fy=505.0 + 50 * index,
                cx=width / 2 - 0.5,
                cy=height / 2 - 0.5,
                translation_cam_from_rig_mm=(10.0 * index, 0.0, 0.0),
            )
        )
    return Rig(cameras=tuple(cameras))


def make_experiment(root: Path, name: str = "exp-a", experiment_id: str | None = None) -> Path:
    """A two-camera experiment of 16-bit PNG frames holding 12-bit values, with extras."""
    folder = root / name
    cameras = []
    for index, (camera_id, (width, height)) in enumerate(SIZES.items()):
        layout = experiment_layout(folder, camera_id)
        for frame in range(N_FRAMES):
            image = np.full((height, width), frame_value(index, frame), np.uint16)
            image[0, 0] = 4095  # the largest 12-bit value
            write_frame(layout.at(layout.frames) / f"frame_{frame + 10:06d}.png", image)
        for frame in range(3):
            write_frame(
                layout.at(layout.background) / f"bg_{frame:03d}.png",
                np.full((height, width), 50, np.uint16),
            )
        for view in range(2):
            write_frame(
                layout.at(layout.board) / f"board_{view:02d}.png", np.zeros((8, 8), np.uint8)
            )
            write_frame(
                layout.at(layout.spheres) / f"spheres_{view:02d}.png", np.zeros((8, 8), np.uint8)
            )
        cameras.append(
            {
                "id": camera_id,
                "frames": layout.frames,
                "bit_depth": 12,
                "background": layout.background,
                "board_images": layout.board,
                "sphere_images": layout.spheres,
            }
        )
    layout = experiment_layout(folder, "cam0")
    write_rig(layout.at(layout.rig), small_rig())
    sphere_layout = layout.at(layout.sphere_layout)
    sphere_layout.parent.mkdir(parents=True, exist_ok=True)
    sphere_layout.write_text(
        yaml.safe_dump({"diameter_mm": 13.09, "centres_mm": [[0, 0, 0], [40, 0, 0], [0, 40, 5]]})
    )
    (folder / "ground_truth").mkdir()
    write_experiment_yaml(
        folder,
        {
            "id": experiment_id or name,
            "fps": 12500,
            "exposure_s": 2.0e-5,
            "density_g_cm3": 2.65,
            "frame_range": [11, 14],
            "calibration": layout.rig,
            "notes": "two cameras, synthetic",
            "targets": {
                "board": {"pattern": "chessboard", "cols": 9, "rows": 6, "square_mm": 25.0},
                "spheres": {"diameter_mm": 13.09, "layout": layout.sphere_layout},
            },
            "cameras": cameras,
        },
    )
    return folder


def load(folder: Path) -> dict[str, Any]:
    return yaml.safe_load((folder / "experiment.yaml").read_text())


def save(folder: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as experiment.yaml without the writer's checks (to make broken files)."""
    (folder / "experiment.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


@pytest.fixture
def experiment_folder(tmp_path: Path) -> Path:
    return make_experiment(tmp_path)


def test_open_experiment_reads_everything(experiment_folder: Path) -> None:
    experiment = open_experiment(experiment_folder)
    assert experiment.id == experiment.experiment_id == "exp-a"
    assert experiment.folder == experiment_folder.resolve()
    assert (experiment.fps, experiment.exposure_s, experiment.density_g_cm3) == (
        12500.0,
        2.0e-5,
        2.65,
    )
    assert experiment.frame_range == (11, 14)
    assert list(experiment.frame_numbers) == [11, 12, 13, 14]
    assert experiment.notes == "two cameras, synthetic"
    assert experiment.camera_ids == ("cam0", "cam1")
    assert experiment.rig is not None and experiment.rig.is_close(small_rig())
    assert experiment.ground_truth == experiment_folder.resolve() / "ground_truth"
    for index, camera_id in enumerate(experiment.camera_ids):
        width, height = SIZES[camera_id]
        source = experiment.frames(camera_id)
        assert (source.width, source.height, source.n_frames) == (width, height, N_FRAMES)
        assert (source.bit_depth, source.stored_bit_depth) == (12, 16)
        assert list(source.frame_numbers) == list(range(10, 10 + N_FRAMES))
        for frame in (15, 10, 13):
            image = experiment.read_frame(camera_id, frame)
            assert image.dtype == np.uint16
            assert int(image[5, 5]) == frame_value(index, frame - 10)
        background = experiment.background_frames(camera_id)
        assert background is not None and background.n_frames == 3
        assert int(background.read(0)[0, 0]) == 50
        camera = experiment.camera(camera_id)
        assert [path.name for path in camera.board_images] == ["board_00.png", "board_01.png"]
        assert [path.name for path in camera.sphere_images] == ["spheres_00.png", "spheres_01.png"]
        assert camera.calibration_path == experiment_folder.resolve() / "rig.yaml"
    board = experiment.targets.board
    assert board is not None
    assert (board.pattern, board.cols, board.rows, board.square_mm) == ("chessboard", 9, 6, 25.0)
    spheres = experiment.targets.spheres
    assert spheres is not None and spheres.diameter_mm == 13.09
    assert spheres.centres_mm is not None
    np.testing.assert_array_equal(spheres.centres_mm, [[0, 0, 0], [40, 0, 0], [0, 40, 5]])
    with pytest.raises(ArchiveError, match=r"has no camera 'cam7'"):
        experiment.frames("cam7")
    # open_experiment also takes the yaml file itself
    assert open_experiment(experiment_folder / "experiment.yaml").camera_ids == ("cam0", "cam1")


def test_writer_output_is_plain_yaml_with_schema_version(experiment_folder: Path) -> None:
    data = load(experiment_folder)
    assert next(iter(data)) == "schema_version" and data["schema_version"] == 1
    assert data["cameras"][0]["frames"] == "cameras/cam0/frames"  # Path written as posix text
    assert not [name for name in os.listdir(experiment_folder) if name.endswith(".tmp")]


def test_write_frame_round_trip_and_checks(tmp_path: Path) -> None:
    import cv2

    rng = np.random.default_rng(0)
    for dtype in (np.uint8, np.uint16):
        image = rng.integers(0, np.iinfo(dtype).max + 1, size=(17, 23), dtype=dtype)
        for suffix in (".png", ".tif"):
            path = write_frame(tmp_path / f"x_{np.dtype(dtype).name}{suffix}", image)
            np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), image)
    with pytest.raises(ArchiveError, match=r"field 'image'.*float64"):
        write_frame(tmp_path / "bad.png", np.zeros((4, 4)))
    with pytest.raises(ArchiveError, match=r"field 'image'.*\(4, 4, 3\)"):
        write_frame(tmp_path / "bad.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ArchiveError, match=r"bad.jpg: field 'path'"):
        write_frame(tmp_path / "bad.jpg", np.zeros((4, 4), np.uint8))
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_layout_matches_the_docs(tmp_path: Path) -> None:
    layout = experiment_layout(tmp_path, "cam1")
    assert layout.frames == Path("cameras/cam1/frames")
    assert layout.background == Path("cameras/cam1/background")
    assert layout.board == Path("cameras/cam1/targets/board")
    assert layout.spheres == Path("cameras/cam1/targets/spheres")
    assert layout.masks == Path("ground_truth/masks/cam1")
    assert layout.at(layout.rig) == tmp_path / "rig.yaml"
    docs = (Path(__file__).resolve().parents[2] / "docs" / "archive.md").read_text()
    for relative in ("cameras/cam0/frames", "cameras/cam0/targets/board", "ground_truth/masks"):
        assert relative in docs
    with pytest.raises(ArchiveError, match="camera_id"):
        experiment_layout(tmp_path, "a/b")


def _expect(
    folder: Path,
    mutate: Any,
    error: type[InputError],
    key: str,
    message: str,
    file: Path | None = None,
) -> InputError:
    """Mutate experiment.yaml, open it, and check the error names ``file`` and ``key``."""
    data = load(folder)
    mutate(data)
    save(folder, data)
    with pytest.raises(error) as info:
        open_experiment(folder)
    text = str(info.value)
    named = file if file is not None else folder.resolve() / "experiment.yaml"
    assert str(named) in text, text
    assert key in text, text
    assert message in text, text
    return info.value


YAML_ERRORS = {
    "unknown top key": (lambda d: d.update(fsp=1), "fsp", "unknown key"),
    "unknown camera key": (
        lambda d: d["cameras"][1].update(frame="x"),
        "cameras[1].frame",
        "unknown key",
    ),
    "unknown board key": (
        lambda d: d["targets"]["board"].update(square=3),
        "targets.board.square",
        "unknown key",
    ),
    "unknown sphere key": (
        lambda d: d["targets"]["spheres"].update(count=12),
        "targets.spheres.count",
        "unknown key",
    ),
    "missing density": (lambda d: d.pop("density_g_cm3"), "density_g_cm3", "is missing"),
    "missing frames": (lambda d: d["cameras"][0].pop("frames"), "cameras[0].frames", "missing"),
    "fps text": (lambda d: d.update(fps="fast"), "fps", "positive number"),
    "fps negative": (lambda d: d.update(fps=-5), "fps", "positive number"),
    "density bool": (lambda d: d.update(density_g_cm3=True), "density_g_cm3", "positive"),
    "frame_range shape": (lambda d: d.update(frame_range=[1]), "frame_range", "[first, last]"),
    "frame_range order": (lambda d: d.update(frame_range=[5, 2]), "frame_range", "first <= last"),
    "first_frame negative": (
        lambda d: d["cameras"][0].update(first_frame=-1),
        "cameras[0].first_frame",
        "integer >= 0",
    ),
    "bit_depth too big": (
        lambda d: d["cameras"][0].update(bit_depth=17),
        "cameras[0].bit_depth",
        "[1, 16]",
    ),
    "duplicate camera": (
        lambda d: d["cameras"][1].update(id="cam0"),
        "cameras[1].id",
        "repeats camera id",
    ),
    "no cameras": (lambda d: d.update(cameras=[]), "cameras", "non-empty list"),
    "bad pattern": (
        lambda d: d["targets"]["board"].update(pattern="chess"),
        "targets.board.pattern",
        "chessboard",
    ),
    "schema version": (lambda d: d.update(schema_version=2), "schema_version", "expected 1"),
    "notes not text": (lambda d: d.update(notes=["a"]), "notes", "a string"),
    "fps absurd": (lambda d: d.update(fps=1e12), "fps", "1 to 5e+07 frames/s"),
    "fps too low": (lambda d: d.update(fps=0.001), "fps", "1 to 5e+07 frames/s"),
    "density absurd": (lambda d: d.update(density_g_cm3=1e308), "density_g_cm3", "0.05 to 25"),
    "exposure longer than a frame": (
        lambda d: d.update(fps=10000.0, exposure_s=0.001),
        "exposure_s",
        "longer than a frame",
    ),
    "gravity in m/s2": (
        lambda d: d.update(gravity_rig_mm_s2=[0, 9.81, 0]),
        "gravity_rig_mm_s2",
        "not a unit vector or m/s²",
    ),
    "gravity shape": (
        lambda d: d.update(gravity_rig_mm_s2=[0, 9810]),
        "gravity_rig_mm_s2",
        "[gx, gy, gz]",
    ),
}


@pytest.mark.parametrize("case", sorted(YAML_ERRORS))
def test_experiment_yaml_errors_name_file_and_key(experiment_folder: Path, case: str) -> None:
    mutate, key, message = YAML_ERRORS[case]
    error = _expect(experiment_folder, mutate, ArchiveError, key, message)
    assert error.field == key
    # the writer refuses the same mapping, naming the same key
    data = load(experiment_folder)
    with pytest.raises(ArchiveError) as info:
        write_experiment_yaml(experiment_folder / "copy", data)
    assert info.value.field == key


def test_missing_camera_folder(experiment_folder: Path) -> None:
    _expect(
        experiment_folder,
        lambda d: d["cameras"][1].update(frames="cameras/cam9/frames"),
        ArchiveError,
        "cameras[1].frames",
        "cam9/frames not found",
    )


def test_frame_counts_differ(experiment_folder: Path) -> None:
    (experiment_folder / "cameras/cam1/frames/frame_000015.png").unlink()
    _expect(
        experiment_folder,
        lambda d: d.pop("frame_range"),
        ArchiveError,
        "cameras[1].frames",
        "holds 5 frames (frames 10 … 14) but camera 0",
    )
    # One camera stopped a frame early: a frame_range that both hold opens the experiment.
    data = load(experiment_folder)
    data["frame_range"] = [10, 14]
    write_experiment_yaml(experiment_folder, data)
    assert open_experiment(experiment_folder).frame_range == (10, 14)
    data["frame_range"] = [10, 15]
    write_experiment_yaml(experiment_folder, data)
    with pytest.raises(
        ArchiveError, match=r"\[10, 15\] but cameras\[1\].frames .* holds frames 10 … 14"
    ):
        open_experiment(experiment_folder)


def test_first_frames_differ(experiment_folder: Path) -> None:
    _expect(
        experiment_folder,
        lambda d: (d.pop("frame_range"), d["cameras"][1].update(first_frame=0)),
        ArchiveError,
        "cameras[1].frames",
        "starts at frame 0 but camera 0 starts at 10",
    )


def test_frame_range_outside_recording(experiment_folder: Path) -> None:
    _expect(
        experiment_folder,
        lambda d: d.update(frame_range=[12, 16]),
        ArchiveError,
        "frame_range",
        "holds frames 10 … 15",
    )


def test_unreadable_first_frame(experiment_folder: Path) -> None:
    bad = experiment_folder / "cameras/cam1/frames/frame_000010.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    error = _expect(experiment_folder, lambda d: None, FrameReadError, "cameras[1].frames", "")
    assert str(bad.resolve()) in str(error) and "cannot be read" in str(error)


def test_values_above_bit_depth(experiment_folder: Path) -> None:
    _expect(
        experiment_folder,
        lambda d: d["cameras"][0].update(bit_depth=10),
        ArchiveError,
        "cameras[0].frames",
        "holds the value 4095, more than 10 bits",
    )


def test_missing_calibration(experiment_folder: Path) -> None:
    _expect(
        experiment_folder,
        lambda d: d.pop("calibration"),
        ArchiveError,
        "cameras[0].calibration",
        "camera 'cam0' has no calibration",
    )
    # without the requirement the experiment opens, with no rig
    experiment = open_experiment(experiment_folder, require_calibration=False)
    assert experiment.rig is None and experiment.calibration_path is None


def test_missing_calibration_file(experiment_folder: Path) -> None:
    (experiment_folder / "rig.yaml").unlink()
    _expect(experiment_folder, lambda d: None, ArchiveError, "calibration", "rig.yaml not found")
    experiment = open_experiment(experiment_folder, require_calibration=False)
    assert experiment.rig is None
    assert experiment.calibration_path == experiment_folder.resolve() / "rig.yaml"


def test_rig_lacks_a_camera(experiment_folder: Path) -> None:
    write_rig(experiment_folder / "rig.yaml", Rig(cameras=(small_rig().cameras[0],)))
    _expect(
        experiment_folder,
        lambda d: None,
        CalibrationFileError,
        "cameras",
        "holds no camera 'cam1'",
        file=experiment_folder.resolve() / "rig.yaml",
    )


def test_rig_image_size_differs_from_frames(experiment_folder: Path) -> None:
    cameras = list(small_rig().cameras)
    cam1 = cameras[1]
    cameras[1] = Camera(
        camera_id="cam1", width=cam1.width + 1, height=cam1.height, fx=1.0, fy=1.0, cx=0, cy=0
    )
    write_rig(experiment_folder / "rig.yaml", Rig(cameras=tuple(cameras)))
    _expect(
        experiment_folder,
        lambda d: None,
        CalibrationFileError,
        "cameras[1].width/height",
        "is 37x28 but its frames",
        file=experiment_folder.resolve() / "rig.yaml",
    )


def test_malformed_rig_file(experiment_folder: Path) -> None:
    (experiment_folder / "rig.yaml").write_text("schema_version: 1\ncameras: [{id: cam0}]\n")
    for require in (True, False):  # a file that exists is checked either way
        with pytest.raises(CalibrationFileError, match=r"rig.yaml: field 'cameras\[0\].width'"):
            open_experiment(experiment_folder, require_calibration=require)


def test_per_camera_calibration_files(experiment_folder: Path) -> None:
    rig = small_rig()
    for camera in rig.cameras:
        write_rig(experiment_folder / "calib" / f"{camera.camera_id}.yaml", Rig((camera,)))
    data = load(experiment_folder)
    data.pop("calibration")
    for entry in data["cameras"]:
        entry["calibration"] = f"calib/{entry['id']}.yaml"
    save(experiment_folder, data)
    experiment = open_experiment(experiment_folder)
    assert experiment.rig is not None and experiment.rig.is_close(rig)
    assert experiment.camera("cam1").calibration_path == (
        experiment_folder.resolve() / "calib" / "cam1.yaml"
    )
    (experiment_folder / "calib" / "cam1.yaml").unlink()
    _expect(experiment_folder, lambda d: None, ArchiveError, "cameras[1].calibration", "not found")


def test_background_and_target_image_errors(experiment_folder: Path) -> None:
    write_frame(experiment_folder / "cameras/cam0/small_bg/b_0.png", np.zeros((3, 3), np.uint16))
    _expect(
        experiment_folder,
        lambda d: d["cameras"][0].update(background="cameras/cam0/small_bg"),
        ArchiveError,
        "cameras[0].background",
        "is 3x3 uint16 but the frames are 40x30 uint16",
    )
    (experiment_folder / "empty").mkdir()
    _expect(
        experiment_folder,
        lambda d: d["cameras"][0].update(
            background="cameras/cam0/background", board_images="empty"
        ),
        ArchiveError,
        "cameras[0].board_images",
        "holds no images",
    )


def test_sphere_layout_errors(experiment_folder: Path) -> None:
    layout = experiment_folder / "targets" / "spheres.yaml"
    layout.write_text(yaml.safe_dump({"centres_mm": [[0, 0], [1, 1]]}))
    _expect(experiment_folder, lambda d: None, ArchiveError, "centres_mm", "shape (2, 2)", layout)
    layout.write_text(yaml.safe_dump({"centres_mm": [[0, 0, 0]], "radius_mm": 6.5}))
    _expect(experiment_folder, lambda d: None, ArchiveError, "radius_mm", "unknown keys", layout)
    layout.write_text(yaml.safe_dump({"centres_mm": [[0, 0, 0]], "diameter_mm": 12.0}))
    _expect(
        experiment_folder,
        lambda d: None,
        ArchiveError,
        "targets.spheres.diameter_mm",
        "is 13.09 but",
    )


def test_mraw_camera_and_its_frame_rate(tmp_path: Path, shared_data: Path) -> None:
    folder = tmp_path / "beam-exp"
    recording = folder / "cameras" / "cam0"
    recording.mkdir(parents=True)
    for suffix in (".mraw", ".cihx"):
        (recording / f"beam{suffix}").symlink_to(shared_data / "photron_mraw" / f"beam{suffix}")
    camera = Camera(camera_id="cam0", width=1024, height=80, fx=900.0, fy=900.0, cx=511.5, cy=39.5)
    write_rig(folder / "rig.yaml", Rig((camera,)))
    data = {
        "id": "beam",
        "fps": 50000,
        "density_g_cm3": 7.85,
        "calibration": "rig.yaml",
        "cameras": [{"id": "cam0", "frames": "cameras/cam0/beam.mraw"}],
    }
    write_experiment_yaml(folder, data)
    experiment = open_experiment(folder)
    assert experiment.frame_range == (0, 3)
    source = experiment.frames("cam0")
    assert (source.kind, source.bit_depth, source.stored_bit_depth) == ("mraw", 12, 16)
    import pyMRAW

    reference, _ = pyMRAW.load_video(str(recording / "beam.cihx"))
    np.testing.assert_array_equal(experiment.read_frame("cam0", 3), reference[3])
    assert source.path == folder.resolve() / "cameras" / "cam0" / "beam.mraw"  # link kept
    _expect(folder, lambda d: d.update(fps=12500), ArchiveError, "fps", "header of")


def test_discover_and_open_archive_with_a_broken_experiment(tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    make_experiment(archive, "b-good")
    make_experiment(archive / "batch", "a-good")
    broken = make_experiment(archive, "c-broken")
    (broken / "cameras/cam0/frames/frame_000012.png").unlink()  # a gap in cam0's numbers
    hidden = make_experiment(archive / ".trash", "old")
    assert hidden.exists()
    found = discover_experiments(archive)
    assert found == [archive / "b-good", archive / "batch" / "a-good", archive / "c-broken"]
    entries = open_archive(archive)
    assert [entry.folder for entry in entries] == found
    assert [entry.ok for entry in entries] == [True, True, False]
    assert entries[0].experiment is not None and entries[0].experiment.id == "b-good"
    assert isinstance(entries[2].error, ArchiveError)
    assert "cameras[0].frames" in str(entries[2].error) and "missing" in str(entries[2].error)
    assert str(broken.resolve() / "experiment.yaml") in str(entries[2].error)
    with pytest.raises(ArchiveError, match="archive folder not found"):
        discover_experiments(tmp_path / "nowhere")


def test_archive_ids_must_be_unique(tmp_path: Path) -> None:
    make_experiment(tmp_path, "one", experiment_id="same")
    make_experiment(tmp_path, "two", experiment_id="same")
    make_experiment(tmp_path, "three")
    entries = open_archive(tmp_path)
    assert [entry.ok for entry in entries] == [False, True, False]  # one, three, two
    assert all("'same' is used by several experiments" in str(e.error) for e in entries[::2])


def test_experiment_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(ArchiveError, match="experiment folder not found"):
        open_experiment(tmp_path / "absent")
    with pytest.raises(ArchiveError, match=r"holds no experiment\.yaml"):
        open_experiment(tmp_path)
    (tmp_path / "notes.yaml").write_text("id: x\n")
    with pytest.raises(ArchiveError, match=r"notes.yaml: is a file but not an experiment"):
        open_experiment(tmp_path / "notes.yaml")
    (tmp_path / "experiment.yaml").write_text("- a list\n")
    with pytest.raises(ArchiveError, match=r"experiment.yaml: top level is list"):
        open_experiment(tmp_path)


def test_write_experiment_yaml_accepts_numpy_and_paths(tmp_path: Path) -> None:
    data = {
        "id": "np",
        "fps": np.float32(12500.0),
        "density_g_cm3": np.float64(2.5),
        "frame_range": (np.int64(0), np.int64(9)),
        "cameras": [{"id": "cam0", "frames": Path("cameras") / "cam0" / "frames"}],
    }
    original = copy.deepcopy(data)
    path = write_experiment_yaml(tmp_path, data)
    written = yaml.safe_load(path.read_text())
    assert written["fps"] == 12500.0 and written["frame_range"] == [0, 9]
    assert written["cameras"][0]["frames"] == "cameras/cam0/frames"
    assert data["frame_range"] == original["frame_range"]  # the caller's mapping is untouched


def test_gravity_default_and_explicit(experiment_folder: Path) -> None:
    assert open_experiment(experiment_folder).gravity_rig_mm_s2 == (0.0, 9806.65, 0.0)
    data = load(experiment_folder)
    data["gravity_rig_mm_s2"] = [9810.0, 0.0, 0.0]
    (experiment_folder / "experiment.yaml").write_text(yaml.safe_dump(data))
    assert open_experiment(experiment_folder).gravity_rig_mm_s2 == (9810.0, 0.0, 0.0)


def test_linked_experiments_are_found_once_and_link_loops_end(
    experiment_folder: Path, tmp_path: Path
) -> None:
    from fragtrack.io.archive import discover_experiments

    archive = tmp_path / "linked-archive"
    archive.mkdir()
    (archive / "exp-link").symlink_to(experiment_folder, target_is_directory=True)
    (archive / "loop").mkdir()
    (archive / "loop" / "back").symlink_to(archive, target_is_directory=True)
    assert discover_experiments(archive) == [archive / "exp-link"]
