"""Frame sources: real Photron recordings against pyMRAW, image folders, video random access."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyMRAW
import pytest
import tifffile

from fragtrack.errors import ArchiveError, FrameReadError
from fragtrack.io.archive import write_frame
from fragtrack.io.frames import ImageFolderSource, VideoSource, open_frame_source
from fragtrack.io.mraw import MrawSource

# The figures of ../shared/data/README.md and of the .cihx headers themselves (recordRate,
# totalFrame, resolution, colorInfo/bit, effectiveBit/depth, shutterSpeedNsec), read by eye.
REAL_MRAW = {
    "ball_12bit": {
        "frames": 15,
        "width": 384,
        "height": 384,
        "bit_depth": 12,
        "stored_bit_depth": 12,
        "fps": 30000.0,
        "exposure_s": 1 / 50000,
    },
    "beam": {
        "frames": 4,
        "width": 1024,
        "height": 80,
        "bit_depth": 12,
        "stored_bit_depth": 16,
        "fps": 50000.0,
        "exposure_s": 5000e-9,
    },
}


@pytest.mark.parametrize("name", sorted(REAL_MRAW))
@pytest.mark.parametrize("suffix", [".cihx", ".mraw"])
def test_real_mraw_header(shared_data: Path, name: str, suffix: str) -> None:
    expected = REAL_MRAW[name]
    source = open_frame_source(shared_data / "photron_mraw" / f"{name}{suffix}")
    assert isinstance(source, MrawSource)
    assert source.header_path.name == f"{name}.cihx"
    assert source.mraw_path.name == f"{name}.mraw"
    assert source.n_frames == expected["frames"]
    assert (source.width, source.height) == (expected["width"], expected["height"])
    assert source.bit_depth == expected["bit_depth"]
    assert source.stored_bit_depth == expected["stored_bit_depth"]
    assert source.fps == expected["fps"]
    # exposure is 1 / shutter rate; the beam header also states it in ns (5000 ns)
    assert source.exposure_s == pytest.approx(expected["exposure_s"], rel=1e-12)
    assert source.dtype == np.uint16
    assert list(source.frame_numbers) == list(range(expected["frames"]))


@pytest.mark.parametrize("name", sorted(REAL_MRAW))
def test_real_mraw_pixels_equal_pymraw(shared_data: Path, name: str) -> None:
    header = shared_data / "photron_mraw" / f"{name}.cihx"
    reference, _ = pyMRAW.load_video(str(header))
    source = open_frame_source(header)
    # every frame, read at random (reverse, then odd/even), must be bit-identical to pyMRAW
    for frame in [*reversed(source.frame_numbers), *source.frame_numbers[1::2]]:
        image = source.read(frame)
        assert image.shape == (source.height, source.width)
        assert image.dtype == np.uint16
        np.testing.assert_array_equal(image, reference[frame])
    # 12 effective bits: the values stay below 4096 and the recording is not blank
    assert int(reference.max()) < 2**12
    assert np.ptp(reference) > 100
    stacked = np.concatenate([chunk for _, chunk in source.iter_chunks(chunk_size=4)])
    np.testing.assert_array_equal(stacked, reference)
    np.testing.assert_array_equal(source.read_many([3, 0]), reference[[3, 0]])
    # the pixel array is a copy: writing to it must not change the next read
    image = source.read(0)
    image[:] = 0
    np.testing.assert_array_equal(source.read(0), reference[0])


def test_mraw_pickles_without_its_memory_map(shared_data: Path) -> None:
    source = open_frame_source(shared_data / "photron_mraw" / "beam.cihx")
    first = source.read(2)
    clone = pickle.loads(pickle.dumps(source))
    assert len(pickle.dumps(source)) < 100_000  # the 655 kB recording is not in the pickle
    np.testing.assert_array_equal(clone.read(2), first)


def _pack12(values: np.ndarray) -> bytes:
    """Pack uint16 values < 4096 two per three bytes, most significant bits first."""
    pairs = values.reshape(-1, 2).astype(np.uint32)
    packed = np.empty((pairs.shape[0], 3), dtype=np.uint8)
    packed[:, 0] = pairs[:, 0] >> 4
    packed[:, 1] = ((pairs[:, 0] & 0xF) << 4) | (pairs[:, 1] >> 8)
    packed[:, 2] = pairs[:, 1] & 0xFF
    return packed.tobytes()


def _write_cih(path: Path, frames: int, width: int, height: int, bit: int, effective: int) -> None:
    lines = [
        "#Camera Information Header",
        "Record Rate(fps) : 20000",
        "Shutter Speed(s) : 1/40000",
        f"Total Frame : {frames}",
        f"Original Total Frame : {frames}",
        f"Image Width : {width}",
        f"Image Height : {height}",
        "Color Type : Mono",
        f"Color Bit : {bit}",
        "File Format : MRaw",
        f"EffectiveBit Depth : {effective}",
        "EffectiveBit Side : Lower",
        "",
    ]
    path.write_text("\n".join(lines) + "\n")


def test_cih_text_header_and_12bit_packing(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    frames = rng.integers(0, 4096, size=(5, 6, 10), dtype=np.uint16)
    (tmp_path / "rec.mraw").write_bytes(b"".join(_pack12(frame) for frame in frames))
    _write_cih(tmp_path / "rec.cih", 5, 10, 6, 12, 12)
    source = open_frame_source(tmp_path / "rec.cih", first_frame=100)
    assert (source.n_frames, source.width, source.height) == (5, 10, 6)
    assert (source.bit_depth, source.stored_bit_depth, source.fps) == (12, 12, 20000.0)
    assert source.exposure_s == pytest.approx(1 / 40000)
    assert list(source.frame_numbers) == [100, 101, 102, 103, 104]
    reference, _ = pyMRAW.load_video(str(tmp_path / "rec.cih"))
    for index in (4, 0, 2):
        # the values we packed, and what pyMRAW unpacks
        np.testing.assert_array_equal(source.read(100 + index), frames[index])
        np.testing.assert_array_equal(source.read(100 + index), reference[index])


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_pymraw_written_recording(tmp_path: Path, bit_depth: int) -> None:
    rng = np.random.default_rng(bit_depth)
    top = 255 if bit_depth == 8 else 4095
    images = rng.integers(0, top + 1, size=(3, 7, 12)).astype(np.uint16)
    mraw, _cih = pyMRAW.save_mraw(images, str(tmp_path / "saved.cih"), bit_depth=bit_depth)
    source = open_frame_source(mraw)
    assert source.dtype == (np.uint8 if bit_depth == 8 else np.uint16)
    assert source.stored_bit_depth == bit_depth
    assert source.bit_depth == (8 if bit_depth == 8 else 12)  # save_mraw writes 12 effective
    for frame in (2, 0, 1):
        np.testing.assert_array_equal(source.read(frame), images[frame])


def test_mraw_errors_name_the_file(tmp_path: Path, shared_data: Path) -> None:
    (tmp_path / "lonely.mraw").write_bytes(b"\0" * 16)
    with pytest.raises(ArchiveError, match=r"lonely.mraw.*no header"):
        open_frame_source(tmp_path / "lonely.mraw")
    shutil.copy(shared_data / "photron_mraw" / "beam.cihx", tmp_path / "short.cihx")
    (tmp_path / "short.mraw").write_bytes(b"\0" * (1024 * 80 * 2 * 3))  # 3 of 4 frames
    with pytest.raises(ArchiveError, match=r"short.mraw") as info:
        open_frame_source(tmp_path / "short.cihx")
    assert info.value.field == "Total Frame"
    (tmp_path / "broken.cihx").write_text("<cih><fileInfo></cih>")
    (tmp_path / "broken.mraw").write_bytes(b"")
    with pytest.raises(ArchiveError, match=r"broken.cihx.*cannot be parsed"):
        open_frame_source(tmp_path / "broken.cihx")
    source = open_frame_source(shared_data / "photron_mraw" / "beam.cihx")
    with pytest.raises(FrameReadError, match=r"beam.mraw.*frame 4 is not in the recording"):
        source.read(4)


def test_image_folder_8_and_16_bit_png_and_tiff(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    # TIFF from tifffile (uncompressed) and from OpenCV (LZW, which tifffile alone cannot decode)
    cases = {
        "png8": (".png", np.uint8, 8, "cv2"),
        "png16": (".png", np.uint16, 16, "cv2"),
        "tif8": (".tif", np.uint8, 8, "tifffile"),
        "tiff16": (".tiff", np.uint16, 16, "tifffile"),
        "tif8-lzw": (".tif", np.uint8, 8, "cv2"),
        "tif16-lzw": (".tif", np.uint16, 16, "cv2"),
    }
    for name, (suffix, dtype, bits, writer) in cases.items():
        folder = tmp_path / name
        folder.mkdir()
        images = rng.integers(0, np.iinfo(dtype).max + 1, size=(4, 9, 13), dtype=dtype)
        for index, image in enumerate(images):
            file = folder / f"shot3_frame_{index + 20:05d}{suffix}"
            if writer == "cv2":
                write_frame(file, image)
            else:
                tifffile.imwrite(file, image)
        (folder / ".hidden_99.png").write_bytes(b"not an image")  # ignored
        source = open_frame_source(folder)
        assert isinstance(source, ImageFolderSource)
        # the frame number is the last run of digits (not the 3 of "shot3")
        assert list(source.frame_numbers) == [20, 21, 22, 23]
        assert (source.width, source.height, source.dtype) == (13, 9, np.dtype(dtype))
        assert (source.bit_depth, source.stored_bit_depth, source.fps) == (bits, bits, None)
        for index in (3, 0, 2, 1):
            np.testing.assert_array_equal(source.read(20 + index), images[index])
        renumbered = open_frame_source(folder, first_frame=0, bit_depth=bits - 2)
        assert renumbered.bit_depth == bits - 2
        with pytest.raises(FrameReadError, match=r"field 'bit_depth'.*more than \d+ bits"):
            renumbered.read(0)  # values of more bits than declared


def test_colour_frames_become_grey(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    bgr = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "c_0.png"), bgr)
    tifffile.imwrite(tmp_path / "c_1.tif", bgr[:, :, ::-1].copy())  # RGB order in TIFF
    source = open_frame_source(tmp_path)
    expected = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    np.testing.assert_array_equal(source.read(0), expected)
    np.testing.assert_array_equal(source.read(1), expected)


def test_image_folder_errors(tmp_path: Path) -> None:
    frame = np.zeros((5, 6), np.uint8)
    gap = tmp_path / "gap"
    for number in (0, 1, 3):
        write_frame(gap / f"f{number:03d}.png", frame)
    with pytest.raises(ArchiveError, match=r"gap: frames 2 … 2 are missing \(1 of 4"):
        open_frame_source(gap)  # a quarter missing: these numbers are not frame numbers
    twice = tmp_path / "twice"
    write_frame(twice / "a_001.png", frame)
    write_frame(twice / "b_001.png", frame)
    with pytest.raises(ArchiveError, match=r"b_001.png: has frame number 1 like a_001.png"):
        open_frame_source(twice)
    nameless = tmp_path / "nameless"
    write_frame(nameless / "first.png", frame)
    with pytest.raises(ArchiveError, match=r"first.png: has no frame number"):
        open_frame_source(nameless)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ArchiveError, match=r"empty: holds no frames"):
        open_frame_source(empty)
    mixed = tmp_path / "mixed"
    write_frame(mixed / "m_0.png", frame)
    write_frame(mixed / "m_1.png", np.zeros((5, 7), np.uint8))
    write_frame(mixed / "m_2.png", np.zeros((5, 6), np.uint16))
    (mixed / "m_3.png").write_bytes(b"\x89PNG broken")
    source = open_frame_source(mixed)  # only the first file is decoded on open
    with pytest.raises(FrameReadError, match=r"m_1.png: field 'frame': frame 1 is \(7, 5\)"):
        source.read(1)
    with pytest.raises(FrameReadError, match=r"m_2.png.*uint16"):
        source.read(2)
    with pytest.raises(FrameReadError, match=r"m_3.png: cannot be read"):
        source.read(3)
    with pytest.raises(FrameReadError, match=r"mixed: field 'frame': frame 7 is not in"):
        source.read(7)
    with pytest.raises(ArchiveError, match=r"field 'bit_depth': is 9"):
        open_frame_source(mixed, bit_depth=9)
    with pytest.raises(ArchiveError, match=r"nothing.xyz: is not a frame source"):
        (tmp_path / "nothing.xyz").write_text("x")
        open_frame_source(tmp_path / "nothing.xyz")
    with pytest.raises(ArchiveError, match=r"absent.avi: frame source not found"):
        open_frame_source(tmp_path / "absent.avi")


def _encode(number: int, height: int = 48, width: int = 96) -> np.ndarray:
    """A frame whose 8 vertical bars (black or white) spell ``number`` in binary."""
    image = np.zeros((height, width, 3), np.uint8)
    bar = width // 8
    for bit in range(8):
        if number >> bit & 1:
            image[:, bit * bar : (bit + 1) * bar] = 255
    return image


def _decode(grey: np.ndarray) -> int:
    bar = grey.shape[1] // 8
    # read each bar's middle only: JPEG ringing at the bar edges stays far from 0 / 255 here
    means = [grey[:, bit * bar + 3 : (bit + 1) * bar - 3].mean() for bit in range(8)]
    return sum(1 << bit for bit, mean in enumerate(means) if mean > 128)


# MJPG has only key frames; mp4v (MPEG-4 part 2) has predicted frames, so a seek must decode
# from the previous key frame: both must land on the exact frame asked for.
@pytest.mark.parametrize(("fourcc", "suffix"), [("MJPG", ".avi"), ("mp4v", ".mp4")])
def test_video_random_access(tmp_path: Path, fourcc: str, suffix: str) -> None:
    path = tmp_path / f"clip{suffix}"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 25.0, (96, 48))
    assert writer.isOpened()
    for number in range(40):
        writer.write(_encode(number * 5 + 1))  # distinct codes, never 0
    writer.release()
    source = open_frame_source(path, first_frame=1000)
    assert isinstance(source, VideoSource)
    assert (source.n_frames, source.width, source.height) == (40, 96, 48)
    assert (source.bit_depth, source.dtype, source.fps) == (8, np.uint8, 25.0)
    order = [1039, 1000, 1017, 1018, 1019, 1003, 1033, 1002]
    for frame in order:
        assert _decode(source.read(frame)) == (frame - 1000) * 5 + 1
    clone = pickle.loads(pickle.dumps(source))
    assert _decode(clone.read(1021)) == 21 * 5 + 1
    chunks = list(source.iter_chunks(chunk_size=16, first=1030, last=1039))
    assert [list(numbers) for numbers, _ in chunks] == [list(range(1030, 1040))]
    assert [_decode(image) for image in chunks[0][1]] == [n * 5 + 1 for n in range(30, 40)]
    with pytest.raises(FrameReadError, match=rf"clip{suffix}.*frame 1040 is not in the recording"):
        source.read(1040)
    source.close()


def test_truncated_video_is_an_error_on_open(tmp_path: Path) -> None:
    path = tmp_path / "whole.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    for number in range(30):
        writer.write(_encode(number, 48, 64))
    writer.release()
    data = path.read_bytes()
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 2])  # the index still says 30
    with pytest.raises(ArchiveError, match=r"cut.avi: the container says 30 frames but its last"):
        open_frame_source(tmp_path / "cut.avi")


def test_a_dropped_frame_leaves_a_gap_that_reads_as_missing(tmp_path: Path) -> None:
    for number in range(20):
        if number != 7:
            write_frame(tmp_path / f"frame_{number:06d}.png", np.full((4, 5), number, np.uint8))
    source = open_frame_source(tmp_path)
    assert (source.first_frame, source.last_frame, len(source)) == (0, 19, 20)
    assert source.missing_frames == (7,) and len(source.files) == 19
    assert source.describe()["missing_frames"] == [7]
    assert source.read(8)[0, 0] == 8 and source.read(6)[0, 0] == 6
    with pytest.raises(FrameReadError, match=r"frame 7 has no file \(missing from the folder\)"):
        source.read(7)
