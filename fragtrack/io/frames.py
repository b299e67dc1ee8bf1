"""Frame sources: lazy, random access to the grey frames of one camera's recording.

A :class:`FrameSource` is a folder of PNG/TIFF images (:class:`ImageFolderSource`), a Photron
``.mraw`` + ``.cihx``/``.cih`` pair (:class:`fragtrack.io.mraw.MrawSource`) or a video file
(:class:`VideoSource`). Opening one reads headers and file lists only; every frame is read when
asked for, in its recorded bit depth (uint8 or uint16, never rescaled).
"""

from __future__ import annotations

import os
import re
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from itertools import pairwise
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tifffile

from fragtrack.errors import ArchiveError, FrameReadError

IMAGE_SUFFIXES = (".png", ".tif", ".tiff")
TIFF_SUFFIXES = (".tif", ".tiff")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv")
MRAW_SUFFIXES = (".mraw", ".cihx", ".cih")
DEFAULT_CHUNK = 64
_DIGITS = re.compile(r"\d+")
MAX_MISSING_FRACTION = 0.1
"""An image folder may miss at most this fraction of its frame numbers (dropped frames)."""


class FrameSource(ABC):
    """The frames of one camera, numbered ``first_frame … first_frame + n_frames - 1``.

    Attributes
    ----------
    kind : str
        ``"images"``, ``"mraw"`` or ``"video"``.
    path : Path
        The folder or file the frames come from.
    n_frames, width, height : int
        Number of frames and image size in pixels.
    bit_depth : int
        Effective bits per pixel: every value is below ``2 ** bit_depth``.
    stored_bit_depth : int
        Bits per pixel in the file (8, 12 for packed MRAW, or 16).
    dtype : numpy.dtype
        ``uint8`` or ``uint16``: the type of the arrays that :meth:`read` returns.
    fps : float or None
        Frame rate from the file's header; None when the format does not record one.
    first_frame : int
        Frame number of the first frame.
    """

    kind: str = ""

    def __init__(
        self,
        path: Path,
        *,
        n_frames: int,
        width: int,
        height: int,
        dtype: np.dtype,
        stored_bit_depth: int,
        bit_depth: int | None,
        fps: float | None,
        first_frame: int,
    ) -> None:
        self.path = Path(path)
        self.n_frames = int(n_frames)
        self.width = int(width)
        self.height = int(height)
        self.dtype = np.dtype(dtype)
        self.stored_bit_depth = int(stored_bit_depth)
        self.fps = None if fps is None else float(fps)
        self.first_frame = int(first_frame)
        container_bits = 8 * self.dtype.itemsize
        if bit_depth is None:
            bit_depth = min(self.stored_bit_depth, container_bits)
        if isinstance(bit_depth, bool) or not isinstance(bit_depth, int | np.integer):
            raise ArchiveError(f"is {bit_depth!r}", path=self.path, field="bit_depth")
        if not 1 <= bit_depth <= min(self.stored_bit_depth, container_bits):
            raise ArchiveError(
                f"is {bit_depth} but the frames are stored with {self.stored_bit_depth} bits",
                path=self.path,
                field="bit_depth",
                expected=f"1 … {min(self.stored_bit_depth, container_bits)}",
            )
        self.bit_depth = int(bit_depth)
        if self.n_frames <= 0:
            raise ArchiveError("holds no frames", path=self.path, expected="at least one frame")

    # -- numbering -------------------------------------------------------------------------

    @property
    def last_frame(self) -> int:
        """Frame number of the last frame."""
        return self.first_frame + self.n_frames - 1

    @property
    def frame_numbers(self) -> range:
        """All frame numbers, in order."""
        return range(self.first_frame, self.first_frame + self.n_frames)

    def __len__(self) -> int:
        return self.n_frames

    def _index(self, frame: int) -> int:
        if isinstance(frame, bool) or not isinstance(frame, int | np.integer):
            raise FrameReadError(
                f"frame {frame!r} is not an integer", path=self.path, field="frame"
            )
        if not self.first_frame <= frame <= self.last_frame:
            raise FrameReadError(
                f"frame {frame} is not in the recording",
                path=self.path,
                field="frame",
                expected=f"{self.first_frame} … {self.last_frame}",
            )
        return int(frame) - self.first_frame

    # -- reading ---------------------------------------------------------------------------

    @abstractmethod
    def _read_index(self, index: int) -> np.ndarray:
        """Decode frame ``first_frame + index`` as a (H, W) array of :attr:`dtype`."""

    def read(self, frame: int) -> np.ndarray:
        """Read one frame.

        Parameters
        ----------
        frame : int
            Frame number (``first_frame`` … ``last_frame``).

        Returns
        -------
        (H, W) ndarray of uint8 or uint16
            The grey frame in its recorded bit depth.

        Raises
        ------
        FrameReadError
            Naming the file and the frame when it is outside the recording, cannot be read,
            or holds values above :attr:`bit_depth`.
        """
        image = self._read_index(self._index(frame))
        if image.shape != (self.height, self.width) or image.dtype != self.dtype:
            raise FrameReadError(
                f"frame {frame} is {image.shape[1::-1]} {image.dtype}",
                path=self.frame_path(frame),
                field="frame",
                expected=f"{self.width}x{self.height} {self.dtype} like the first frame",
            )
        self._check_values(frame, image)
        return image

    def _check_values(self, frame: int, image: np.ndarray) -> None:
        """Refuse a frame with values above the declared bit depth: a corrupt frame or a wrong
        ``bit_depth``, whose pixels would move detections (a segmentation skips it)."""
        limit = (1 << self.bit_depth) - 1
        if self.bit_depth >= 8 * self.dtype.itemsize or int(image.max()) <= limit:
            return
        count = int(np.count_nonzero(image > limit))
        raise FrameReadError(
            f"frame {frame} holds the value {int(image.max())}, more than {self.bit_depth} bits "
            f"({count} pixels above {limit})",
            path=self.frame_path(frame),
            field="bit_depth",
            expected=f"values below {limit + 1}, or a larger bit_depth",
        )

    def frame_path(self, frame: int) -> Path:
        """The file that holds ``frame`` (the source's path unless frames are single files)."""
        return self.path

    def read_many(self, frames: Iterable[int]) -> np.ndarray:
        """Read several frames into a (N, H, W) array, in the order given."""
        numbers = [int(frame) for frame in frames]
        stack = np.empty((len(numbers), self.height, self.width), dtype=self.dtype)
        for slot, frame in enumerate(numbers):
            stack[slot] = self.read(frame)
        return stack

    def iter_chunks(
        self,
        chunk_size: int = DEFAULT_CHUNK,
        first: int | None = None,
        last: int | None = None,
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield ``(frame_numbers (n,), frames (n, H, W))`` chunks over ``first … last``.

        ``first`` and ``last`` (inclusive) default to the whole recording.
        """
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ArchiveError(f"is {chunk_size!r}", field="chunk_size", expected="an int >= 1")
        first = self.first_frame if first is None else first
        last = self.last_frame if last is None else last
        self._index(first)
        self._index(last)
        for start in range(first, last + 1, chunk_size):
            numbers = np.arange(start, min(start + chunk_size, last + 1))
            yield numbers, self.read_many(numbers)

    def __iter__(self) -> Iterator[np.ndarray]:
        for frame in self.frame_numbers:
            yield self.read(frame)

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary: kind, path, frames, size, bit depths, fps, numbering."""
        return {
            "kind": self.kind,
            "path": str(self.path),
            "frames": self.n_frames,
            "first_frame": self.first_frame,
            "last_frame": self.last_frame,
            "width": self.width,
            "height": self.height,
            "bit_depth": self.bit_depth,
            "stored_bit_depth": self.stored_bit_depth,
            "dtype": self.dtype.name,
            "fps": self.fps,
        }

    def close(self) -> None:  # noqa: B027 - optional hook, most sources hold no handle
        """Release any open file handle (the source reopens it when read again)."""

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({str(self.path)!r}, frames={self.n_frames}, "
            f"{self.width}x{self.height}, {self.bit_depth} bit)"
        )


def to_grey(image: np.ndarray, *, rgb: bool) -> np.ndarray:
    """A (H, W) grey image from a grey, grey+alpha, colour or colour+alpha image.

    ``rgb`` says the channel order is RGB (tifffile) rather than BGR (OpenCV).
    """
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] == 2:
        return np.ascontiguousarray(image[:, :, 0])
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = {
            (3, False): cv2.COLOR_BGR2GRAY,
            (3, True): cv2.COLOR_RGB2GRAY,
            (4, False): cv2.COLOR_BGRA2GRAY,
            (4, True): cv2.COLOR_RGBA2GRAY,
        }[(image.shape[2], rgb)]
        return cv2.cvtColor(np.ascontiguousarray(image), code)
    raise ValueError(f"image of shape {image.shape} is not a grey or colour image")


def _decode(path: Path) -> np.ndarray | None:
    """OpenCV's decoding of ``path``; from its bytes when the name is not UTF-8 (OpenCV
    crashes on such a name)."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        data = np.frombuffer(Path(path).read_bytes(), dtype=np.uint8)
        return cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def read_image_file(path: Path) -> np.ndarray:
    """Decode one PNG/TIFF file as a grey (H, W) uint8 or uint16 array.

    Raises
    ------
    FrameReadError
        Naming ``path`` when it cannot be decoded or holds another pixel type.
    """
    try:
        raw = _decode(path)
        if raw is not None:
            image = to_grey(raw, rgb=False)
        elif path.suffix.lower() in TIFF_SUFFIXES:
            # OpenCV's libtiff reads most TIFFs (LZW and deflate included); tifffile reads
            # some that it does not (its first page), without codecs that need imagecodecs.
            image = to_grey(np.asarray(tifffile.imread(path, key=0)), rgb=True)
        else:
            raise ValueError("OpenCV cannot decode it")
    except (OSError, ValueError, cv2.error, tifffile.TiffFileError) as exc:
        raise FrameReadError(f"cannot be read: {exc}", path=path) from exc
    if image.dtype not in (np.uint8, np.uint16):
        raise FrameReadError(
            f"has pixel type {image.dtype}", path=path, expected="8-bit or 16-bit unsigned"
        )
    return image


class ImageFolderSource(FrameSource):
    """A folder of PNG/TIFF files, one per frame.

    The frame number of a file is the last run of digits in its name (``frame_000123.png`` is
    123). With ``first_frame`` given, the file with the smallest number is that frame and the
    others follow. Hidden files (``.name``) are ignored. The first file is decoded when the
    source is opened; every other frame's size and type are checked when it is read.

    A frame dropped by the camera or lost in a copy leaves a gap in the numbers: the source
    still spans first … last, :attr:`missing_frames` lists the gaps, and reading one raises a
    :class:`FrameReadError` that says the file is missing (the pipeline skips that frame for
    that camera and reports it). More than :data:`MAX_MISSING_FRACTION` of the span missing
    is an error: the numbers are then not frame numbers (time stamps, every n-th frame).
    """

    kind = "images"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        first_frame: int | None = None,
        bit_depth: int | None = None,
        fps: float | None = None,
    ) -> None:
        folder = Path(path)
        if not folder.is_dir():
            raise ArchiveError("is not a folder of frames", path=folder)
        files = sorted(
            entry
            for entry in folder.iterdir()
            if entry.suffix.lower() in IMAGE_SUFFIXES
            and not entry.name.startswith(".")
            and entry.is_file()
        )
        if not files:
            raise ArchiveError(
                "holds no frames", path=folder, expected="PNG or TIFF files (.png, .tif, .tiff)"
            )
        numbered: dict[int, Path] = {}
        for file in files:
            runs = _DIGITS.findall(file.stem)
            if not runs:
                raise ArchiveError(
                    "has no frame number in its name", path=file, expected="e.g. frame_000123.png"
                )
            number = int(runs[-1])
            if number in numbered:
                raise ArchiveError(
                    f"has frame number {number} like {numbered[number].name}", path=file
                )
            numbered[number] = file
        numbers = sorted(numbered)
        span = numbers[-1] - numbers[0] + 1
        gaps = [(a + 1, b - 1) for a, b in pairwise(numbers) if b != a + 1]
        if span - len(numbers) > MAX_MISSING_FRACTION * span:
            listed = ", ".join(f"{a} … {b}" for a, b in gaps[:3])
            raise ArchiveError(
                f"frames {listed}{' …' if len(gaps) > 3 else ''} are missing "
                f"({span - len(numbers)} of {span}: numbers must be frame numbers)",
                path=folder,
                expected=f"a file for every frame {numbers[0]} … {numbers[-1]} but a few",
            )
        self._files: list[Path | None] = [
            numbered.get(n) for n in range(numbers[0], span + numbers[0])
        ]
        first = read_image_file(self._files[0])  # type: ignore[arg-type]
        super().__init__(
            folder,
            n_frames=span,
            width=first.shape[1],
            height=first.shape[0],
            dtype=first.dtype,
            stored_bit_depth=8 * first.dtype.itemsize,
            bit_depth=bit_depth,
            fps=fps,
            first_frame=numbers[0] if first_frame is None else first_frame,
        )

    @property
    def files(self) -> tuple[Path, ...]:
        """The frame files in frame order (the missing frames have none)."""
        return tuple(file for file in self._files if file is not None)

    @property
    def missing_frames(self) -> tuple[int, ...]:
        """Frame numbers inside the span that have no file."""
        return tuple(self.first_frame + i for i, file in enumerate(self._files) if file is None)

    def frame_path(self, frame: int) -> Path:
        return self._files[self._index(frame)] or self.path

    def _read_index(self, index: int) -> np.ndarray:
        file = self._files[index]
        if file is None:
            raise FrameReadError(
                f"frame {self.first_frame + index} has no file (missing from the folder)",
                path=self.path,
                field="frame",
            )
        return read_image_file(file)

    def describe(self) -> dict[str, Any]:
        summary = super().describe()
        files = self.files
        summary["first_file"] = files[0].name
        summary["last_file"] = files[-1].name
        summary["missing_frames"] = list(self.missing_frames)
        return summary


class VideoSource(FrameSource):
    """A video file read with OpenCV; frames are converted to 8-bit grey.

    Random access seeks with ``CAP_PROP_POS_FRAMES``; reading frames in order does not seek.
    The first and the last frame are decoded when the source is opened, so a frame count in
    the container that the stream does not hold is an error at once.
    """

    kind = "video"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        first_frame: int | None = None,
        bit_depth: int | None = None,
    ) -> None:
        file = Path(path)
        if not file.is_file():
            raise ArchiveError("video file not found", path=file)
        self._capture: cv2.VideoCapture | None = None
        self._next_index = 0
        self._file = file
        capture = self._open()
        n_frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = capture.get(cv2.CAP_PROP_FPS)
        if n_frames <= 0:
            raise ArchiveError("holds no frames (or OpenCV cannot count them)", path=file)
        self.path = file
        self.first_frame = 0
        self.n_frames = n_frames
        first = self._decode(0)
        super().__init__(
            file,
            n_frames=n_frames,
            width=first.shape[1],
            height=first.shape[0],
            dtype=np.uint8,
            stored_bit_depth=8,
            bit_depth=bit_depth,
            fps=fps if fps and np.isfinite(fps) and fps > 0 else None,
            first_frame=0 if first_frame is None else first_frame,
        )
        try:
            self._decode(n_frames - 1)
        except FrameReadError as exc:
            raise ArchiveError(
                f"the container says {n_frames} frames but its last one cannot be decoded",
                path=file,
                expected="a video whose frame count is right (re-encode or use image files)",
            ) from exc

    def _open(self) -> cv2.VideoCapture:
        if self._capture is None:
            capture = cv2.VideoCapture(str(self._file))
            if not capture.isOpened():
                raise ArchiveError("cannot be opened as a video by OpenCV", path=self._file)
            self._capture = capture
            self._next_index = 0
        return self._capture

    def _decode(self, index: int) -> np.ndarray:
        capture = self._open()
        try:
            if index != self._next_index:
                capture.set(cv2.CAP_PROP_POS_FRAMES, float(index))
            ok, image = capture.read()
        except cv2.error:
            ok, image = False, None
        if not ok or image is None:
            self.close()
            raise FrameReadError(
                f"frame {self.first_frame + index} (index {index}) cannot be decoded",
                path=self._file,
                field="frame",
            )
        self._next_index = index + 1
        return to_grey(image, rgb=False)

    def _read_index(self, index: int) -> np.ndarray:
        return self._decode(index)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_capture"] = None
        state["_next_index"] = 0
        return state


def open_frame_source(
    path: str | os.PathLike[str],
    first_frame: int | None = None,
    bit_depth: int | None = None,
) -> FrameSource:
    """Open the frame source at ``path``, chosen by what it is.

    Parameters
    ----------
    path : path
        A folder of PNG/TIFF frames, a ``.mraw`` / ``.cihx`` / ``.cih`` file, or a video file
        (``.avi``, ``.mp4``, ``.mov``, ``.mkv``).
    first_frame : int, optional
        Frame number of the first frame. Default: the number in the first file's name for an
        image folder, 0 for MRAW and video.
    bit_depth : int, optional
        Effective bits per pixel when the file does not say (e.g. 12-bit data in 16-bit PNG);
        at most the stored bit depth.

    Raises
    ------
    ArchiveError
        Naming ``path`` when it does not exist, is of no known kind or its header is malformed.
    FrameReadError
        When the first frame cannot be read.
    """
    source = Path(path)
    if first_frame is not None and (
        isinstance(first_frame, bool) or not isinstance(first_frame, int) or first_frame < 0
    ):
        raise ArchiveError(f"is {first_frame!r}", path=source, field="first_frame", expected=">= 0")
    if source.is_dir():
        return ImageFolderSource(source, first_frame=first_frame, bit_depth=bit_depth)
    suffix = source.suffix.lower()
    if suffix in MRAW_SUFFIXES:
        from fragtrack.io.mraw import MrawSource

        return MrawSource(source, first_frame=first_frame, bit_depth=bit_depth)
    if not source.exists():
        raise ArchiveError("frame source not found", path=source)
    if suffix in VIDEO_SUFFIXES:
        return VideoSource(source, first_frame=first_frame, bit_depth=bit_depth)
    raise ArchiveError(
        f"is not a frame source (suffix {source.suffix!r})",
        path=source,
        expected="a folder of PNG/TIFF, a .mraw/.cihx/.cih file or a video "
        f"({', '.join(VIDEO_SUFFIXES)})",
    )
