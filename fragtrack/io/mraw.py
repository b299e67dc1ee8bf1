"""Photron recordings: a ``.mraw`` file of raw frames with its ``.cihx`` (XML) or ``.cih`` header.

The header is parsed with pyMRAW's ``get_cih``. Frames are read one at a time at their byte
offset (``os.pread``), so that any frame is read without loading the recording and a long
recording read from start to end leaves no pages of it in the process (a memory map would keep
every page it touched resident until the kernel reclaims them): 8-bit and 16-bit
frames are the mapped words (little endian, as pyMRAW reads them), 12-bit packed frames (two
pixels in three bytes, most significant bits first) are unpacked to uint16 exactly as
``pyMRAW.load_video`` unpacks them.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from fragtrack.compiled import compiled
from fragtrack.errors import ArchiveError, FrameReadError
from fragtrack.io.frames import FrameSource

HEADER_SUFFIXES = (".cihx", ".cih")
_REQUIRED = ("Total Frame", "Image Width", "Image Height", "Color Bit", "Record Rate(fps)")


def find_mraw_pair(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(mraw, header)`` for a ``.mraw``, ``.cihx`` or ``.cih`` path: the two files side by side.

    Raises
    ------
    ArchiveError
        Naming the file that is missing.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".mraw":
        mraw = path
        headers = [path.with_suffix(s) for s in HEADER_SUFFIXES]
        headers += [path.with_suffix(s.upper()) for s in HEADER_SUFFIXES]
        found = [header for header in headers if header.is_file()]
        if not mraw.is_file():
            raise ArchiveError("MRAW file not found", path=mraw)
        if not found:
            raise ArchiveError(
                "has no header beside it",
                path=mraw,
                expected=f"{path.with_suffix('.cihx').name} or {path.with_suffix('.cih').name}",
            )
        return mraw, found[0]
    if suffix in HEADER_SUFFIXES:
        if not path.is_file():
            raise ArchiveError("Photron header not found", path=path)
        for candidate in (path.with_suffix(".mraw"), path.with_suffix(".MRAW")):
            if candidate.is_file():
                return candidate, path
        raise ArchiveError(
            "has no .mraw beside it", path=path, expected=path.with_suffix(".mraw").name
        )
    raise ArchiveError(f"suffix {path.suffix!r}", path=path, expected=".mraw, .cihx or .cih")


def _as_int(cih: dict[str, Any], key: str, header: Path) -> int:
    value = cih.get(key)
    try:
        number = int(str(value).strip())
    except ValueError as exc:
        raise ArchiveError(f"is {value!r}", path=header, field=key, expected="an integer") from exc
    return number


def _as_float(value: Any) -> float | None:
    try:
        return float(Fraction(str(value).strip()))
    except (ValueError, ZeroDivisionError):
        return None


def read_header(header: Path) -> dict[str, Any]:
    """The header of a Photron recording as pyMRAW's ``get_cih`` returns it, checked.

    Raises
    ------
    ArchiveError
        Naming the header and the key when the file cannot be parsed or a key is missing.
    """
    import pyMRAW  # imported here: it compiles numba kernels on import

    try:
        cih = pyMRAW.get_cih(str(header))
    except Exception as exc:  # pyMRAW raises bare Exception, KeyError, expat errors ...
        raise ArchiveError(
            f"cannot be parsed as a Photron header: {type(exc).__name__}: {exc}", path=header
        ) from exc
    for key in _REQUIRED:
        if key not in cih:
            raise ArchiveError("is missing from the header", path=header, field=key)
    file_format = str(cih.get("File Format", "mraw")).strip().lower()
    if file_format != "mraw":
        raise ArchiveError(f"is {file_format!r}", path=header, field="File Format", expected="MRaw")
    color = str(cih.get("Color Type", "Mono")).strip().lower()
    if color != "mono":
        raise ArchiveError(
            f"is {color!r}", path=header, field="Color Type", expected="Mono (grey) recordings"
        )
    return cih


class MrawSource(FrameSource):
    """A Photron ``.mraw`` recording with its ``.cihx``/``.cih`` header.

    Attributes beyond :class:`FrameSource`: ``header_path``, ``mraw_path``, ``header`` (the
    ``get_cih`` dict), ``exposure_s`` (from the shutter speed, or None), ``camera_name``.

    ``bit_depth`` is the header's effective bit depth when its effective bits sit on the lower
    side of the word; when they sit on the higher side the values span the whole word and the
    stored depth is reported.
    """

    kind = "mraw"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        first_frame: int | None = None,
        bit_depth: int | None = None,
    ) -> None:
        self.mraw_path, self.header_path = find_mraw_pair(path)
        cih = read_header(self.header_path)
        self.header = cih
        n_frames = _as_int(cih, "Total Frame", self.header_path)
        width = _as_int(cih, "Image Width", self.header_path)
        height = _as_int(cih, "Image Height", self.header_path)
        stored = _as_int(cih, "Color Bit", self.header_path)
        if stored not in (8, 12, 16):
            raise ArchiveError(
                f"is {stored}", path=self.header_path, field="Color Bit", expected="8, 12 or 16"
            )
        if width <= 0 or height <= 0 or n_frames <= 0:
            raise ArchiveError(
                f"says {n_frames} frames of {width}x{height}",
                path=self.header_path,
                field="Total Frame / Image Width / Image Height",
                expected="positive numbers",
            )
        if stored == 12 and (width * height) % 2:
            raise ArchiveError(
                f"12-bit packed frames of {width}x{height} (odd pixel count)",
                path=self.header_path,
                expected="an even number of pixels per frame",
            )
        effective = stored
        if "EffectiveBit Depth" in cih:
            effective = _as_int(cih, "EffectiveBit Depth", self.header_path)
        side = str(cih.get("EffectiveBit Side", "Lower")).strip().lower()
        if side not in ("lower", "higher"):
            raise ArchiveError(
                f"is {side!r}", path=self.header_path, field="EffectiveBit Side", expected="Lower"
            )
        if side == "higher" or not 1 <= effective <= stored:
            effective = stored
        fps = _as_float(cih["Record Rate(fps)"])
        if fps is None or fps <= 0:
            raise ArchiveError(
                f"is {cih['Record Rate(fps)']!r}",
                path=self.header_path,
                field="Record Rate(fps)",
                expected="a positive frame rate",
            )
        shutter = _as_float(cih.get("Shutter Speed(s)"))
        # pyMRAW's "Shutter Speed(s)" is the shutter as a rate (1/s) for .cihx and "1/N" or N
        # in .cih; the exposure time is its reciprocal.
        self.exposure_s = 1.0 / shutter if shutter and shutter > 1.0 else shutter or None
        self.camera_name = cih.get("Camera Type")
        self._frame_bytes = width * height * stored // 8
        size = self.mraw_path.stat().st_size
        if size < n_frames * self._frame_bytes:
            raise ArchiveError(
                f"holds {size} bytes but the header says {n_frames} frames of {self._frame_bytes}"
                f" bytes ({width}x{height}, {stored} bit)",
                path=self.mraw_path,
                expected=f"at least {n_frames * self._frame_bytes} bytes",
                field="Total Frame",
            )
        self._fd: int | None = None
        super().__init__(
            self.mraw_path,
            n_frames=n_frames,
            width=width,
            height=height,
            dtype=np.uint8 if stored == 8 else np.uint16,
            stored_bit_depth=stored,
            bit_depth=effective if bit_depth is None else bit_depth,
            fps=fps,
            first_frame=0 if first_frame is None else first_frame,
        )

    def _bytes(self, index: int) -> np.ndarray:
        if self._fd is None:
            try:
                self._fd = os.open(self.mraw_path, os.O_RDONLY)
            except OSError as exc:
                raise FrameReadError(f"cannot be opened: {exc}", path=self.mraw_path) from exc
        try:
            raw = os.pread(self._fd, self._frame_bytes, index * self._frame_bytes)
        except OSError as exc:
            raise FrameReadError(
                f"frame {self.first_frame + index} cannot be read: {exc}", path=self.mraw_path
            ) from exc
        if len(raw) != self._frame_bytes:
            raise FrameReadError(
                f"frame {self.first_frame + index} is cut short ({len(raw)} of "
                f"{self._frame_bytes} bytes)",
                path=self.mraw_path,
            )
        return np.frombuffer(raw, dtype=np.uint8)

    def _read_index(self, index: int) -> np.ndarray:
        raw = self._bytes(index)
        shape = (self.height, self.width)
        if self.stored_bit_depth == 8:
            return np.array(raw).reshape(shape)
        if self.stored_bit_depth == 16:
            return np.frombuffer(raw, dtype="<u2").astype(np.uint16).reshape(shape)
        return _unpack12(raw).reshape(shape)

    def close(self) -> None:
        fd, self._fd = getattr(self, "_fd", None), None
        if fd is not None:
            os.close(fd)

    def __del__(self) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fd"] = None
        return state

    def describe(self) -> dict[str, Any]:
        summary = super().describe()
        summary.update(
            header=str(self.header_path),
            exposure_s=self.exposure_s,
            camera=None if self.camera_name is None else str(self.camera_name),
            recorded_frames=self.header.get("Original Total Frame"),
        )
        return summary


@compiled
def _unpack12(raw: np.ndarray) -> np.ndarray:
    """(2n,) uint16 of 12-bit packed bytes (3n,): two pixels in three bytes, big-endian
    (the first pixel's 8 high bits, its 4 low bits with the second's 4 high, the second's 8
    low)."""
    pixels = np.empty(2 * (len(raw) // 3), np.uint16)
    for k in range(len(raw) // 3):
        a, b, c = np.uint16(raw[3 * k]), np.uint16(raw[3 * k + 1]), np.uint16(raw[3 * k + 2])
        pixels[2 * k] = (a << 4) | (b >> 4)
        pixels[2 * k + 1] = ((b & 0x0F) << 8) | c
    return pixels
