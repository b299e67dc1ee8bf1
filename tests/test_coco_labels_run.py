"""A small synthetic run: its mask and box AP in ``fragtrack evaluate``, its COCO export read
back as label images, and ``fragtrack train-maskrcnn`` on those COCO labels alone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fragtrack.cli import main
from fragtrack.evaluate import detection_average_precision
from fragtrack.io.annotations import labelled_frames, read_labels, truth_masks
from fragtrack.io.coco_labels import CocoFrame
from fragtrack.io.maskrcnn_weights import read_weights
from fragtrack.io.tables import read_table
from fragtrack.schema import DETECTIONS
from fragtrack.segmentation.average_precision import contour_mask

SIZE = 256
CAMERAS = ("cam0", "cam1")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(archive, store, the experiment's COCO export)."""
    root = tmp_path_factory.mktemp("coco-run")
    archive, store = root / "archive", root / "store"
    args = ["synth", str(archive), "--experiments", "1", "--fragments", "3", "--frames", "10"]
    assert main([*args, "--size", str(SIZE), "--seed", "3", "--quiet"]) == 0
    assert main(["run", str(archive), "--store", str(store), "--in-process", "--quiet"]) == 0
    exports = root / "exports"
    assert main(["export", str(store), "--format", "coco", "--out", str(exports)]) == 0
    return archive, store, exports / "exp-000" / "instances.json"


def _detections(store: Path):  # type: ignore[no-untyped-def]
    return read_table(store / "exp-000" / "detections.parquet", DETECTIONS)


def test_evaluate_reports_mask_and_box_ap(run, capsys):
    archive, store, _ = run
    capsys.readouterr()
    assert main(["evaluate", "--store", str(store), "--truth", str(archive), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    detection = result["experiments"]["exp-000"]["detection"]
    # The figures are the library's on the same tables and true masks.
    truth = {
        (camera_id, frame): read_labels(path, (SIZE, SIZE))
        for camera_id in CAMERAS
        for frame, path in truth_masks(archive / "exp-000", camera_id).items()
    }
    ap = detection_average_precision(_detections(store), truth, min_area_px=20.0)
    for key in ("mask_ap50", "mask_ap", "box_ap50", "box_ap"):
        assert detection[key] == pytest.approx(getattr(ap, key))
    assert detection["ap_frames"] == 20 and detection["ap_fragments"] == ap.fragments > 0
    for key in ("mask_ap50", "mask_ap", "box_ap50", "box_ap", "ap_frames"):  # one experiment
        assert result["overall"]["detection"][key] == detection[key]
    # Three fragments apart on a clean backdrop: background subtraction finds them all, with
    # sub-pixel outlines that hold at the strict thresholds too.
    assert detection["mask_ap50"] >= 0.95 and detection["mask_ap"] >= 0.8
    assert 0.0 < detection["box_ap"] <= detection["box_ap50"] <= 1.0
    assert main(["evaluate", "--store", str(store), "--truth", str(archive)]) == 0
    table = capsys.readouterr().out
    assert "mask AP50" in table and "box AP" in table
    overall, experiment = table.splitlines()[1:3]
    assert overall.split()[-4:] == experiment.split()[-4:]
    assert experiment.split()[-4] == f"{detection['mask_ap50']:.3f}"


def _labelled_copy(run, folder: Path, *, masks: bool = True) -> Path:  # type: ignore[no-untyped-def]
    """A copy of the archive with the COCO export in each camera's annotations."""
    archive, _, export = run
    shutil.copytree(archive, folder)
    experiment = folder / "exp-000"
    if not masks:
        shutil.rmtree(experiment / "ground_truth" / "masks")
    for camera_id in CAMERAS:
        (experiment / "annotations" / camera_id).mkdir(parents=True)
        shutil.copy(export, experiment / "annotations" / camera_id / "instances_default.json")
    return folder


def test_the_coco_export_reads_back_as_the_detections(run, tmp_path):
    _, store, _ = run
    experiment = _labelled_copy(run, tmp_path / "labelled") / "exp-000"
    detections = _detections(store)
    checked = 0
    for camera_id in CAMERAS:
        found = labelled_frames(experiment, camera_id)
        mine = detections[detections["camera_id"] == camera_id]
        assert set(found) == set(mine["frame"])
        for frame, source in found.items():
            assert isinstance(source, CocoFrame)  # the file wins over the true masks
            labels = read_labels(source, (SIZE, SIZE))
            rows = mine[mine["frame"] == frame].sort_values("detection_id")
            assert labels.max() == len(rows)
            for k, flat in enumerate(rows["contour_uv_px"], start=1):
                drawn = contour_mask(flat, (SIZE, SIZE))
                iou = np.count_nonzero(drawn & (labels == k)) / np.count_nonzero(
                    drawn | (labels == k)
                )
                assert iou >= 0.95, (camera_id, frame, k)
                checked += 1
    assert checked == len(detections) > 0


def test_train_maskrcnn_on_coco_labels_alone(run, tmp_path, capsys):
    archive = _labelled_copy(run, tmp_path / "labelled", masks=False)
    out = tmp_path / "w.pt"
    args = ["train-maskrcnn", str(archive), "--out", str(out), "--iterations", "3"]
    args += ["--frames-per-camera", "2", "--threads", "1", "--quiet"]
    assert main(args) == 0
    training = read_weights(out).training
    assert training["experiments"] == "exp-000 (4 frames)" and training["crops"] > 0
    # A broken file of one camera: that camera is named and skipped, the other still trains.
    broken = archive / "exp-000" / "annotations" / "cam1" / "instances_default.json"
    document = json.loads(broken.read_text())
    index = next(
        i for i, a in enumerate(document["annotations"]) if a["attributes"]["camera_id"] == "cam1"
    )
    document["annotations"][index]["segmentation"] = [[1.0, 2.0]]
    broken.write_text(json.dumps(document))
    capsys.readouterr()
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "camera cam1" in err and str(broken) in err
    assert f"annotations[{index}].segmentation[0]" in err and "at least 3 points" in err
    assert read_weights(out).training["experiments"] == "exp-000 (2 frames)"
