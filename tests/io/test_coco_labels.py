"""COCO instance segmentation files as label images: polygons, both RLE forms, the frame
number rule, the precedence of sources and the errors that name file and field."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from pycocotools import mask as coco_mask

from fragtrack.errors import ArchiveError
from fragtrack.io.annotations import labelled_frames, read_labels
from fragtrack.io.coco_labels import CocoFrame

SHAPE = (40, 60)  # height, width
CATEGORIES = [
    {"id": 1, "name": "fragment"},
    {"id": 2, "name": "Shadow"},
    {"id": 3, "name": "dust particle"},
    {"id": 4, "name": "__ignore__"},  # Labelme's
]


def _square(u0: int, v0: int, u1: int, v1: int) -> list[float]:
    """The COCO polygon of the pixels u0…u1-1, v0…v1-1 (corners at pixel edges)."""
    return [float(u0), float(v0), float(u1), float(v0), float(u1), float(v1), float(u0), float(v1)]


def _document(images: list[dict], annotations: list[dict]) -> dict:
    for index, annotation in enumerate(annotations, start=1):
        annotation.setdefault("id", index)
        annotation.setdefault("category_id", 1)
        annotation.setdefault("iscrowd", 0)
    return {"images": images, "annotations": annotations, "categories": CATEGORIES}


def _image(image_id: int, name: str, **extra: object) -> dict:
    return {"id": image_id, "file_name": name, "width": SHAPE[1], "height": SHAPE[0], **extra}


def _write(folder: Path, camera_id: str, name: str, document: dict) -> Path:
    path = folder / "annotations" / camera_id / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document))
    return path


def _uncompressed(mask: np.ndarray) -> dict:
    """COCO's uncompressed RLE: run lengths in column-major order, starting with zeros."""
    flat = mask.ravel(order="F").astype(np.int8)
    edges = np.flatnonzero(np.diff(flat)) + 1
    runs = np.diff(np.concatenate([[0], edges, [flat.size]])).tolist()
    if flat[0]:
        runs = [0, *runs]
    return {"size": list(mask.shape), "counts": runs}


def test_polygons_give_one_label_per_fragment_later_ones_on_top(tmp_path):
    images = [
        _image(1, "frames/000123.png"),
        _image(2, "cam0_7.jpg"),
        _image(3, "whatever.png", frame_index=9),
        _image(4, "frames/000010.png"),  # listed by the tool, labelled by nobody
    ]
    annotations = [
        {"image_id": 1, "segmentation": [_square(5, 5, 20, 15)]},
        {"image_id": 1, "segmentation": [_square(15, 10, 30, 25)]},  # over the first
        {"image_id": 1, "segmentation": [_square(40, 5, 45, 10), _square(50, 5, 55, 10)]},
        {"image_id": 1, "category_id": 2, "segmentation": [_square(0, 30, 60, 40)]},
        {"image_id": 2, "segmentation": [_square(1, 2, 4, 6)]},
        {"image_id": 2, "category_id": 4, "segmentation": [_square(10, 10, 30, 30)]},
        {"image_id": 3, "category_id": 3, "segmentation": [_square(1, 2, 4, 6)]},
    ]
    _write(tmp_path, "cam0", "instances_default.json", _document(images, annotations))
    found = labelled_frames(tmp_path, "cam0")
    assert sorted(found) == [7, 9, 123]
    assert all(isinstance(source, CocoFrame) for source in found.values())

    expected = np.zeros(SHAPE, np.int32)
    expected[5:15, 5:20] = 1
    expected[10:25, 15:30] = 2
    expected[5:10, 40:45] = expected[5:10, 50:55] = 3  # two polygons, one fragment
    np.testing.assert_array_equal(read_labels(found[123], SHAPE), expected)
    small = np.zeros(SHAPE, np.int32)
    small[2:6, 1:4] = 1
    np.testing.assert_array_equal(read_labels(found[7], SHAPE), small)
    # Only dust in frame 9: labelled, and it holds no fragment.
    assert not read_labels(found[9], SHAPE).any()


def test_compressed_and_uncompressed_run_lengths(tmp_path):
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    disc = (xx - 20.3) ** 2 + (yy - 18.6) ** 2 <= 9.5**2
    ring = ((xx - 44) ** 2 + (yy - 20) ** 2 <= 12**2) & ((xx - 44) ** 2 + (yy - 20) ** 2 > 5**2)
    corner = (xx < 4) & (yy < 3)  # starts at pixel (0, 0): the first run of zeros is empty
    compressed = coco_mask.encode(np.asfortranarray(disc.astype(np.uint8)))
    compressed["counts"] = compressed["counts"].decode("ascii")
    images = [_image(1, "000004.png"), _image(2, "000005.png")]
    annotations = [
        {"image_id": 1, "segmentation": compressed},
        {"image_id": 1, "segmentation": _uncompressed(ring), "iscrowd": 1},
        {"image_id": 2, "segmentation": _uncompressed(corner), "iscrowd": 1},
    ]
    _write(tmp_path, "cam1", "rle.json", _document(images, annotations))
    found = labelled_frames(tmp_path, "cam1")
    expected = np.zeros(SHAPE, np.int32)
    expected[disc] = 1
    expected[ring] = 2
    np.testing.assert_array_equal(read_labels(found[4], SHAPE), expected)
    np.testing.assert_array_equal(read_labels(found[5], SHAPE), corner.astype(np.int32))


def test_a_label_image_wins_over_coco_which_wins_over_the_true_masks(tmp_path):
    for relative in ("ground_truth/masks/cam0", "annotations/cam0"):
        (tmp_path / relative).mkdir(parents=True)
    truth = np.zeros(SHAPE, np.uint8)
    truth[0:3, 0:3] = 1
    for frame in (1, 2, 3):
        cv2.imwrite(str(tmp_path / "ground_truth/masks/cam0" / f"{frame:06d}.png"), truth)
    painted = np.zeros(SHAPE, np.uint16)
    painted[10:12, 10:12] = 7
    cv2.imwrite(str(tmp_path / "annotations/cam0/000002.png"), painted)
    images = [_image(1, "000002.png"), _image(2, "000003.png")]
    annotations = [{"image_id": i, "segmentation": [_square(30, 30, 35, 35)]} for i in (1, 2)]
    _write(tmp_path, "cam0", "a.json", _document(images, annotations))
    found = labelled_frames(tmp_path, "cam0")
    assert sorted(found) == [1, 2, 3]
    assert read_labels(found[1], SHAPE)[1, 1] == 1  # the renderer's
    assert read_labels(found[2], SHAPE)[11, 11] == 7  # the label image
    assert read_labels(found[3], SHAPE)[32, 32] == 1  # the COCO file's


def test_entries_of_another_camera_are_left_out(tmp_path):
    images = [_image(1, "cam0/000001.png", camera_id="cam0", frame=1)]
    images.append(_image(2, "cam1/000001.png", camera_id="cam1", frame=1))
    annotations = [
        {"image_id": 1, "segmentation": [_square(0, 0, 5, 5)]},
        {"image_id": 2, "segmentation": [_square(10, 10, 20, 20)]},
    ]
    document = _document(images, annotations)
    for camera_id in ("cam0", "cam1"):
        _write(tmp_path, camera_id, "instances.json", document)
    cam0 = read_labels(labelled_frames(tmp_path, "cam0")[1], SHAPE)
    cam1 = read_labels(labelled_frames(tmp_path, "cam1")[1], SHAPE)
    assert np.count_nonzero(cam0) == 25 and np.count_nonzero(cam1) == 100


def _bad(tmp_path: Path, images: list[dict], annotations: list[dict]) -> Path:
    return _write(tmp_path, "cam0", "bad.json", _document(images, annotations))


@pytest.mark.parametrize(
    ("segmentation", "field"),
    [
        ([[1.0, 2.0, 3.0, 4.0]], r"annotations\[3\]\.segmentation\[0\]"),
        ("polygon", r"annotations\[3\]\.segmentation'"),
        ({"size": [10, 10], "counts": "abc"}, r"annotations\[3\]\.segmentation\.size"),
        ({"size": [40, 60], "counts": [5, 10]}, r"annotations\[3\]\.segmentation\.counts"),
    ],
)
def test_a_bad_segmentation_names_file_and_field(tmp_path, segmentation, field):
    annotations = [{"image_id": 1, "segmentation": [_square(0, 0, 5, 5)]} for _ in range(3)]
    annotations.append({"image_id": 1, "segmentation": segmentation})
    path = _bad(tmp_path, [_image(1, "000001.png")], annotations)
    with pytest.raises(ArchiveError, match=rf"bad\.json: field '{field}") as caught:
        labelled_frames(tmp_path, "cam0")
    assert str(caught.value).startswith(str(path))


def test_other_bad_files_name_file_and_field(tmp_path):
    folder = tmp_path / "annotations" / "cam0"
    folder.mkdir(parents=True)
    (folder / "broken.json").write_text("{not json")
    with pytest.raises(ArchiveError, match=r"broken\.json: cannot be read as JSON"):
        labelled_frames(tmp_path, "cam0")
    (folder / "broken.json").unlink()

    square = [{"image_id": 1, "segmentation": [_square(0, 0, 5, 5)]}]
    _bad(tmp_path, [_image(1, "no-digits.png")], square)
    with pytest.raises(ArchiveError, match=r"field 'images\[0\]\.file_name'.*frame_index"):
        labelled_frames(tmp_path, "cam0")
    _bad(tmp_path, [_image(1, "000001.png")], [{**square[0], "image_id": 5}])
    with pytest.raises(ArchiveError, match=r"field 'annotations\[0\]\.image_id'"):
        labelled_frames(tmp_path, "cam0")
    _bad(tmp_path, [_image(1, "000001.png")], [{**square[0], "category_id": 9}])
    with pytest.raises(ArchiveError, match=r"field 'annotations\[0\]\.category_id'"):
        labelled_frames(tmp_path, "cam0")
    _bad(tmp_path, [_image(1, "a/000001.png"), _image(2, "b/000001.png")], square)
    with pytest.raises(ArchiveError, match=r"field 'images\[1\]'.*frame 1"):
        labelled_frames(tmp_path, "cam0")

    _bad(tmp_path, [_image(1, "000001.png")], square)
    _write(tmp_path, "cam0", "second.json", _document([_image(1, "000001.png")], square))
    with pytest.raises(ArchiveError, match=r"second\.json.*labels frame 1, as does bad\.json"):
        labelled_frames(tmp_path, "cam0")
    (folder / "second.json").unlink()

    found = labelled_frames(tmp_path, "cam0")
    with pytest.raises(ArchiveError, match=r"field 'images\[0\]\.width/height'.*60×40 px"):
        read_labels(found[1], (48, 64))
    corrupt = {"size": [40, 60], "counts": "0"}
    _bad(tmp_path, [_image(1, "000001.png")], [{"image_id": 1, "segmentation": corrupt}])
    with pytest.raises(ArchiveError, match=r"annotations\[0\]\.segmentation'.*cannot be decoded"):
        read_labels(labelled_frames(tmp_path, "cam0")[1], SHAPE)
