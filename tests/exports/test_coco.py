"""COCO instance segmentation: pycocotools loads it, each mask decodes to its detection's area,
and each annotation names its detection and track."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fragtrack.exports.coco import coco_document
from fragtrack.io.store import ArtifactStore
from tests.exports.small_store import EXPERIMENT

coco_module = pytest.importorskip("pycocotools.coco")
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation:DeprecationWarning")


def test_pycocotools_loads_it_and_masks_have_the_detections_areas(small_store, tmp_path):
    store = ArtifactStore(small_store, create=False)
    keys = store.experiment(EXPERIMENT)
    detections = store.read_table(keys.detections)
    tracks = store.read_table(keys.tracks)
    document = coco_document(
        detections,
        tracks,
        {"cam0": (256, 256), "cam1": (256, 256)},
        camera_ids=("cam0", "cam1"),
        experiment_id=EXPERIMENT,
    )
    path = tmp_path / "instances.json"
    path.write_text(json.dumps(document, allow_nan=False))
    coco = coco_module.COCO(str(path))
    assert coco.loadCats(coco.getCatIds()) == [
        {"id": 1, "name": "fragment", "supercategory": "fragment"}
    ]
    assert len(coco.getImgIds()) == len(detections[["camera_id", "frame"]].drop_duplicates())
    annotations = coco.loadAnns(coco.getAnnIds())
    assert len(annotations) == len(detections)
    by_key = detections.set_index(["camera_id", "frame", "detection_id"])
    owners = {
        (camera, int(f), int(d)): int(t)
        for camera, column in (("cam0", "detection_id_a"), ("cam1", "detection_id_b"))
        for f, d, t in zip(tracks["frame"], tracks[column], tracks["track_id"], strict=True)
        if d >= 0
    }
    for annotation in annotations:
        attributes = annotation["attributes"]
        key = (attributes["camera_id"], attributes["frame"], attributes["detection_id"])
        detection = by_key.loc[key]
        image = coco.loadImgs(annotation["image_id"])[0]
        assert (image["camera_id"], image["frame"]) == key[:2]
        assert attributes["track_id"] == owners.get(key)
        mask = coco.annToMask(annotation)
        # the rasterised sub-pixel contour covers the detection's sub-pixel area, to within
        # the pixels its outline cuts (a fragment of ~600 px has a ~90 px outline)
        assert mask.sum() == pytest.approx(detection["area_px"], rel=0.02)
        assert annotation["area"] == pytest.approx(detection["area_px"])
        rows, cols = np.nonzero(mask)
        x, y, w, h = annotation["bbox"]
        assert x <= cols.min() and cols.max() < x + w + 1
        assert y <= rows.min() and rows.max() < y + h + 1
    assert {a["attributes"]["track_id"] for a in annotations} == {1, 2}
