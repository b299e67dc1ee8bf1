"""Frame I/O speed: writing PNG frames, reading them, Photron MRAW and video random access.

Run: ``.venv/bin/python -m benchmarks.bench_frame_io [--size 1024] [--frames 40]``. Prints
milliseconds per frame for each source and checks that every frame read back is the frame
written (a benchmark of a reader that returns wrong pixels would be meaningless).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from fragtrack.io.archive import write_frame
from fragtrack.io.frames import open_frame_source


def _scene(rng: np.random.Generator, size: int, frames: int, top: int) -> np.ndarray:
    """(frames, size, size) uint16: a lit backdrop, a moving dark disc and sensor noise."""
    v, u = np.mgrid[0:size, 0:size]
    backdrop = 0.55 * top + 0.15 * top * (u / size) - 0.1 * top * (v / size)
    stack = np.empty((frames, size, size), np.uint16)
    for index in range(frames):
        image = backdrop.copy()
        cu, cv = size * (0.2 + 0.6 * index / max(frames - 1, 1)), size * 0.5
        image[(u - cu) ** 2 + (v - cv) ** 2 < (size / 12) ** 2] = 0.15 * top
        image += rng.normal(0.0, 0.01 * top, image.shape)
        stack[index] = np.clip(image, 0, top).astype(np.uint16)
    return stack


def _pack12(frames: np.ndarray) -> bytes:
    pairs = frames.reshape(-1, 2).astype(np.uint32)
    packed = np.empty((pairs.shape[0], 3), np.uint8)
    packed[:, 0] = pairs[:, 0] >> 4
    packed[:, 1] = ((pairs[:, 0] & 0xF) << 4) | (pairs[:, 1] >> 8)
    packed[:, 2] = pairs[:, 1] & 0xFF
    return packed.tobytes()


def _cih(path: Path, frames: int, size: int, bit: int) -> None:
    path.write_text(
        "\n".join(
            [
                "#Camera Information Header",
                "Record Rate(fps) : 12500",
                "Shutter Speed(s) : 1/50000",
                f"Total Frame : {frames}",
                f"Image Width : {size}",
                f"Image Height : {size}",
                "Color Type : Mono",
                f"Color Bit : {bit}",
                "File Format : MRaw",
                "EffectiveBit Depth : 12",
                "EffectiveBit Side : Lower",
                "",
                "",
            ]
        )
    )


def _time(label: str, count: int, work: Callable[[], None]) -> float:
    start = time.perf_counter()
    work()
    per_frame_ms = 1000.0 * (time.perf_counter() - start) / count
    print(f"   {label:<44s} {per_frame_ms:8.2f} ms/frame", flush=True)
    return per_frame_ms


def _check_reads(source, expected: np.ndarray, order: Sequence[int]) -> Callable[[], None]:
    def work() -> None:
        for index in order:
            if not np.array_equal(source.read(source.first_frame + int(index)), expected[index]):
                raise AssertionError(f"{source.path}: frame {index} differs from what was written")

    return work


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args(list(argv) if argv is not None else None)
    size, n = args.size, args.frames
    rng = np.random.default_rng(0)
    frames12 = _scene(rng, size, n, 4095)
    frames8 = (frames12 >> 4).astype(np.uint8)
    order = rng.permutation(n)
    print(f"   {n} frames of {size}x{size}; reads in random order, every pixel checked")
    with tempfile.TemporaryDirectory(prefix="bench-frame-io-") as tmp:
        root = Path(tmp)
        for label, stack in (("8-bit", frames8), ("16-bit (12-bit values)", frames12)):
            folder = root / label.split()[0]
            _time(
                f"write_frame PNG {label}",
                n,
                lambda folder=folder, stack=stack: [
                    write_frame(folder / f"frame_{i:06d}.png", image)
                    for i, image in enumerate(stack)
                ],
            )
            megabytes = sum(p.stat().st_size for p in folder.iterdir()) / n / 1e6
            print(f"   {'':<44s} {megabytes:8.2f} MB/frame on disk")
            source = open_frame_source(folder)
            _time(f"read PNG {label}", n, _check_reads(source, stack, order))
        (root / "rec12.mraw").write_bytes(_pack12(frames12))
        _cih(root / "rec12.cih", n, size, 12)
        source = open_frame_source(root / "rec12.cih")
        _time("read MRAW 12-bit packed (one frame each)", n, _check_reads(source, frames12, order))
        frames12.astype("<u2").tofile(root / "rec16.mraw")
        _cih(root / "rec16.cih", n, size, 16)
        source = open_frame_source(root / "rec16.cih")
        _time("read MRAW 16-bit (one frame each)", n, _check_reads(source, frames12, order))
        import pyMRAW

        _time(
            "pyMRAW.load_video 12-bit (whole recording)",
            n,
            lambda: pyMRAW.load_video(str(root / "rec12.cih")),
        )
        video = root / "clip.avi"
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (size, size))
        for image in frames8:
            writer.write(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
        writer.release()
        source = open_frame_source(video)
        # MJPG is lossy: only the timing is of interest here, not the pixel values
        _time("read video MJPG, in order", n, lambda: [source.read(i) for i in range(n)])
        _time("read video MJPG, random order", n, lambda: [source.read(int(i)) for i in order])
    return 0


if __name__ == "__main__":
    sys.exit(main())
