"""Predicted precision of calibration designs (board × views), without rendering.

For each design, both cameras of ``make_rig(seed)`` for ``--seeds`` seeds are calibrated from
the true corner projections of the design's poses plus Gaussian noise (``--noise`` px, 2D RMS),
``--reps`` noise draws per camera. Printed: the worst focal error and σ(f) of the adjustment, the
worst principal-point error and largest σ(cx), σ(cy) (the target 0.5 px needs 3 σ < 0.5 px), and
the residual distortion over the whole image (worst, and RMS over all draws).

Run: ``.venv/bin/python -m benchmarks.bench_calibration_design [--seeds 3] [--reps 3]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fragtrack.calibration import calibrate_intrinsics
from fragtrack.calibration.compare import residual_distortion_px
from fragtrack.camera import project
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig

B = targets.BoardSpec
FOUNDATION = targets.ViewDesign()
STRONG = targets.ViewDesign(max_tilt_deg=60.0, min_tilt_frac=0.5, fill=(0.8, 1.2))
ROLLED = targets.ViewDesign(roll_steps=4, roll_jitter_deg=15.0)
STRONG_ROLLED = targets.ViewDesign(
    max_tilt_deg=60.0, min_tilt_frac=0.5, roll_steps=4, roll_jitter_deg=15.0, fill=(0.8, 1.2)
)
NARROW = targets.NARROW_FIELD_DESIGN
DESIGNS = [
    ("9×6, 6 mm (foundation)", B("chessboard", 9, 6, 6.0), 16, FOUNDATION),
    ("9×6, 6 mm (foundation)", B("chessboard", 9, 6, 6.0), 36, FOUNDATION),
    ("9×6, 6 mm, tilts 30–60°", B("chessboard", 9, 6, 6.0), 36, STRONG),
    ("9×6, 6 mm, 4 rolls", B("chessboard", 9, 6, 6.0), 36, ROLLED),
    ("14×9, 4 mm, foundation views", B("chessboard", 14, 9, 4.0), 36, FOUNDATION),
    ("14×9, 4 mm, tilts 30–60°, 4 rolls", B("chessboard", 14, 9, 4.0), 36, STRONG_ROLLED),
    ("23×16, 3 mm, tilts 30–60°, 4 rolls", B("chessboard", 23, 16, 3.0), 36, STRONG_ROLLED),
    ("23×16, 3 mm, NARROW_FIELD_DESIGN", B("chessboard", 23, 16, 3.0), 16, NARROW),
    ("23×16, 3 mm, NARROW_FIELD_DESIGN", B("chessboard", 23, 16, 3.0), 24, NARROW),
    ("23×16, 3 mm, NARROW_FIELD_DESIGN", B("chessboard", 23, 16, 3.0), 36, NARROW),
]


def predict(
    board: targets.BoardSpec,
    n_views: int,
    design: targets.ViewDesign,
    seeds: int,
    reps: int,
    noise_px: float,
) -> np.ndarray:
    """(seeds · 2 · reps, 5) rows: focal error %, σ(f) %, pp error px, σ(pp) px, distortion px."""
    rows = []
    for seed in range(seeds):
        for camera in make_rig(np.random.default_rng(seed)).cameras:
            rng = np.random.default_rng([seed, 2])
            local = camera.with_pose(np.eye(3), np.zeros(3))
            truth = [
                project(local.with_pose(p[:3, :3], p[:3, 3]), board.object_points())
                for p in targets.sample_view_poses(camera, board, n_views, rng, design)
            ]
            for _ in range(reps):
                noisy = [t + rng.normal(0.0, noise_px / np.sqrt(2), t.shape) for t in truth]
                result = calibrate_intrinsics(
                    noisy, board, (camera.width, camera.height), object_point_precision=False
                )
                est = result.camera
                rows.append(
                    [
                        100 * max(abs(est.fx / camera.fx - 1), abs(est.fy / camera.fy - 1)),
                        100 * result.std["fx"] / camera.fx,
                        max(abs(est.cx - camera.cx), abs(est.cy - camera.cy)),
                        max(result.std["cx"], result.std["cy"]),
                        residual_distortion_px(est, camera, step_px=32.0),
                    ]
                )
    return np.array(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--noise", type=float, default=0.1, help="corner noise, px (2D RMS)")
    args = parser.parse_args(argv)
    print(
        "| board, views | corners | focal err max / σ(f) | pp err max / σ(pp) max "
        "| 3σ(pp) < 0.5 | distortion max / RMS | s |"
    )
    for name, board, n_views, design in DESIGNS:
        start = time.perf_counter()
        a = predict(board, n_views, design, args.seeds, args.reps, args.noise)
        print(
            f"| {name}, {n_views} | {board.n_points} "
            f"| {a[:, 0].max():.3f} / {a[:, 1].max():.3f} % "
            f"| {a[:, 2].max():.2f} / {a[:, 3].max():.2f} px "
            f"| {'yes' if 3 * a[:, 3].max() < 0.5 else 'no'} "
            f"| {a[:, 4].max():.3f} / {np.sqrt(np.mean(a[:, 4] ** 2)):.3f} px "
            f"| {time.perf_counter() - start:.0f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
