"""Calibration accuracy against issue 3's targets, on real and synthetic data.

Prints, for each figure, the measured value, the target and PASS/FAIL:

- real: OpenCV's stereo sample (``shared/data/opencv_stereo``), left camera against OpenCV's
  published calibration, with our adaptive sub-pixel window and with OpenCV's 11-px window;
  the rig of the pair from ``cv2.stereoCalibrate`` with its epipolar RMS;
- synthetic intrinsics: the board of ``fragtrack synth`` (``writer.BOARD``, 23×16 corners of
  3 mm, views of ``NARROW_FIELD_DESIGN``; ``--board chessboard:9x6 --square-mm 6 --design
  foundation`` gives the foundation's) rendered through both cameras of the paper-like rig
  (``make_rig``) for several seeds and view counts; also the true corners of the same design's
  poses with 0.1 px (2D RMS) Gaussian noise;
- synthetic rig: the sphere target (12 spheres of 13.09 mm) in 1 or several positions, with the
  true intrinsics and end to end (intrinsics from the rendered boards).

Run: ``.venv/bin/python -m benchmarks.bench_calibration [--seeds 3] [--views 16 36]``.
``--noise-only`` skips the rendering (true corners + noise only; fast, for comparing designs).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fragtrack.calibration import (
    calibrate_intrinsics,
    calibrate_rig_from_boards,
    calibrate_rig_from_spheres,
    detect_board,
    detect_spheres,
    parse_board,
)
from fragtrack.calibration.compare import (
    direction_angle_deg,
    residual_distortion_px,
    rotation_angle_deg,
)
from fragtrack.camera import project, relative_pose
from fragtrack.io.calibration_report import read_target_image
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig
from fragtrack.synth.writer import BOARD

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "opencv_stereo"
VIEWS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")
DIAMETER = 13.09


def _line(name: str, value: float, target: float | None, unit: str, below: bool = True) -> None:
    verdict = ""
    if target is not None:
        verdict = "PASS" if (abs(value) < target if below else abs(value) > target) else "FAIL"
    target_text = "" if target is None else f"target {'<' if below else '>'} {target:g} {unit}"
    print(f"  {name:<52s} {value:>10.4f} {unit:<4s} {target_text:<20s} {verdict}", flush=True)


def real() -> None:
    print("Real: OpenCV stereo sample, 13 pairs, 9×6 board, 25 mm", flush=True)
    if not DATA.is_dir():
        print(f"  skipped: {DATA} not found")
        return
    board = parse_board("chessboard:9x6", 25.0)
    images = {
        s: [read_target_image(DATA / f"{s}{v}.jpg") for v in VIEWS] for s in ("left", "right")
    }
    results = {}
    for label, window in (("adaptive window", None), ("OpenCV's 11-px window", 11)):
        points = {
            s: [detect_board(im, board, subpix_half_window=window) for im in images[s]]
            for s in images
        }
        for side in ("left", "right"):
            names = [f"{side}{v}.jpg" for v in VIEWS]
            results[side] = calibrate_intrinsics(
                points[side], board, (640, 480), names=names, camera_id=side
            )
        left = results["left"]
        cam = left.camera
        print(f" left camera, {label}:")
        _line("fx vs OpenCV 535.92 (%)", 100 * (cam.fx / 535.92 - 1), 0.5, "%")
        _line("fy vs OpenCV 535.92 (%)", 100 * (cam.fy / 535.92 - 1), 0.5, "%")
        _line("cx vs OpenCV 342.28", cam.cx - 342.28, 2.0, "px")
        _line("cy vs OpenCV 235.57", cam.cy - 235.57, 2.0, "px")
        _line("RMS after rejection", left.rms_px, 0.30, "px")
        _line("σ0", left.sigma0_px, None, "px")
        _line("left02 per-view RMS", left.per_view_rms_px["left02.jpg"], None, "px")
        print(
            f"  rejected: {list(left.rejected) or 'none'}; std fx {left.std['fx']:.3f} px, "
            f"cx {left.std['cx']:.3f} px; object-point RMS X/Y/Z "
            f"{np.round(left.object_point_rms_mm * 1000, 1)} µm"
        )
        keep = [
            i
            for i, v in enumerate(VIEWS)
            if f"left{v}.jpg" not in left.rejected
            and f"right{v}.jpg" not in results["right"].rejected
        ]
        p0 = [points["left"][i] if i in keep else None for i in range(len(VIEWS))]
        p1 = [points["right"][i] if i in keep else None for i in range(len(VIEWS))]
        stereo = calibrate_rig_from_boards(left.camera, results["right"].camera, board, p0, p1)
        _line("stereo epipolar RMS (reported)", stereo.epipolar_rms_px, None, "px")
        _line("stereo baseline", stereo.scale["baseline_mm"], None, "mm")


DESIGNS = {"narrow": targets.NARROW_FIELD_DESIGN, "foundation": targets.ViewDesign()}


def _true_corner_views(
    camera, board: targets.BoardSpec, n_views: int, rng, noise_px: float, design
) -> list[np.ndarray]:
    local = camera.with_pose(np.eye(3), np.zeros(3))
    out = []
    for pose in targets.sample_view_poses(camera, board, n_views, rng, design):
        truth = project(local.with_pose(pose[:3, :3], pose[:3, 3]), board.object_points())
        out.append(truth + rng.normal(0.0, noise_px / np.sqrt(2), truth.shape))
    return out


def _detection_errors(views, points) -> np.ndarray:
    """(M, 2) detected − true corners of all found views (OpenCV may number from the far end)."""
    errors = []
    for view, found in zip(views, points, strict=True):
        if found is None:
            continue
        if np.abs(found - view.corners_px).max() > 3.0:
            found = found[::-1]
        errors.append(found - view.corners_px)
    return np.vstack(errors)


def _intrinsic_errors(result, camera, points) -> list[float]:
    est = result.camera
    return [
        100 * max(abs(est.fx / camera.fx - 1), abs(est.fy / camera.fy - 1)),
        max(abs(est.cx - camera.cx), abs(est.cy - camera.cy)),
        residual_distortion_px(est, camera),
        residual_distortion_px(est, camera, within=np.vstack([p for p in points if p is not None])),
        max(result.std["cx"], result.std["cy"]),
        100 * max(result.std["fx"] / camera.fx, result.std["fy"] / camera.fy),
    ]


def synthetic(
    seeds: int,
    view_counts: list[int],
    board: targets.BoardSpec,
    design: targets.ViewDesign,
    noise_only: bool = False,
) -> None:
    print(
        f"Synthetic intrinsics: {board.pattern} {board.cols}×{board.rows}, {board.square_mm} mm, "
        f"make_rig cameras (1024², f≈2600), {design}"
    )
    for n_views in view_counts:
        rendered, noisy, timings, detection = [], [], [], []
        for seed in range(seeds):
            rig = make_rig(np.random.default_rng(seed))
            for camera in rig.cameras:
                if not noise_only:
                    start = time.perf_counter()
                    views = targets.render_board_views(
                        camera, board, n_views, np.random.default_rng([seed, 1]), design=design
                    )
                    timings.append((time.perf_counter() - start) / n_views)
                    points = [detect_board(v.image, board) for v in views]
                    detection.append(_detection_errors(views, points))
                    result = calibrate_intrinsics(
                        points, board, (camera.width, camera.height), object_point_precision=False
                    )
                    rendered.append(_intrinsic_errors(result, camera, points))
                corners = _true_corner_views(
                    camera, board, n_views, np.random.default_rng([seed, 2]), 0.1, design
                )
                result = calibrate_intrinsics(
                    corners, board, (camera.width, camera.height), object_point_precision=False
                )
                noisy.append(_intrinsic_errors(result, camera, corners))
        for label, rows in (("rendered images", rendered), ("true corners + 0.1 px", noisy)):
            if not rows:
                continue
            worst = np.max(np.array(rows), axis=0)
            print(f" {n_views} views, {label}, worst of {len(rows)} cameras:")
            _line("focal error (%)", worst[0], 0.1, "%")
            _line("principal point error", worst[1], 0.5, "px")
            _line("residual distortion (max over image)", worst[2], 0.05, "px")
            _line("residual distortion (max where the points are)", worst[3], 0.05, "px")
            _line("largest σ(cx), σ(cy) from the adjustment", worst[4], None, "px")
            _line("largest σ(fx)/fx, σ(fy)/fy (%)", worst[5], None, "%")
        if detection:
            errors = np.vstack(detection)
            rms = float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))
            _line("corner detection RMS (2D), rendered", rms, None, "px")
            print(f"  rendering: {np.mean(timings):.2f} s per 1024² board view")


def _rig_errors(result, rig) -> tuple[float, float, float]:
    rotation, translation = relative_pose(*rig.cameras)
    r_est, t_est = relative_pose(*result.rig.cameras)
    return (
        rotation_angle_deg(r_est, rotation),
        direction_angle_deg(t_est, translation),
        100 * abs(np.linalg.norm(t_est) / np.linalg.norm(translation) - 1),
    )


def synthetic_rig(
    seeds: int,
    n_positions: int,
    board_views: int,
    board: targets.BoardSpec,
    design: targets.ViewDesign,
) -> None:
    print(f"Synthetic rig: 12 spheres of {DIAMETER} mm, make_rig, {seeds} seeds")
    rows: dict[str, list[tuple[float, float, float]]] = {}
    for seed in range(seeds):
        rig = make_rig(np.random.default_rng(seed))
        rng = np.random.default_rng([seed, 3])
        layout = targets.sphere_target_layout(rng, rig=rig)
        positions = targets.sphere_target_positions(rig, layout, n_positions, rng)
        images = [targets.render_sphere_target(rig, p, DIAMETER, rng=rng) for p in positions]
        true0, true1 = (c.with_pose(np.eye(3), np.zeros(3)) for c in rig.cameras)
        estimated = []
        for camera in rig.cameras:
            views = targets.render_board_views(
                camera, board, board_views, np.random.default_rng([seed, 1]), design=design
            )
            points = [detect_board(v.image, board) for v in views]
            estimated.append(
                calibrate_intrinsics(
                    points,
                    board,
                    (camera.width, camera.height),
                    camera_id=camera.camera_id,
                    object_point_precision=False,
                ).camera
            )
        centred = layout - layout.mean(axis=0)
        for label, (c0, c1) in (
            ("true intrinsics", (true0, true1)),
            (f"intrinsics from {board_views} {board.pattern} views", tuple(estimated)),
        ):
            obs = [
                (detect_spheres(im["cam0"], c0), detect_spheres(im["cam1"], c1)) for im in images
            ]
            for count in sorted({1, n_positions}):
                result = calibrate_rig_from_spheres(
                    c0, c1, obs[:count], DIAMETER, layout_mm=centred
                )
                rows.setdefault(f"{label}, {count} position(s)", []).append(
                    _rig_errors(result, rig)
                )
    for label, values in rows.items():
        worst = np.max(np.array(values), axis=0)
        print(f" {label}, worst of {len(values)}:")
        _line("rotation error", worst[0], 0.05, "deg")
        _line("baseline direction error", worst[1], 0.1, "deg")
        _line("scale error (%)", worst[2], 0.1, "%")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--views", type=int, nargs="+", default=[16, 36])
    parser.add_argument("--positions", type=int, default=4)
    parser.add_argument(
        "--board",
        default=f"{BOARD.pattern}:{BOARD.cols}x{BOARD.rows}",
        help="synthetic board PATTERN:COLSxROWS (default: fragtrack synth's; the foundation's "
        "was chessboard:9x6 of 6 mm)",
    )
    parser.add_argument("--square-mm", type=float, default=BOARD.square_mm)
    parser.add_argument(
        "--design",
        choices=sorted(DESIGNS),
        default="narrow",
        help="view design: NARROW_FIELD_DESIGN (fragtrack synth's) or the foundation's",
    )
    parser.add_argument("--noise-only", action="store_true", help="no rendering (intrinsics)")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--only", choices=("intrinsics", "rig"), help="one synthetic part only")
    args = parser.parse_args(argv)
    board = parse_board(args.board, args.square_mm)
    design = DESIGNS[args.design]
    start = time.perf_counter()
    if not args.skip_real:
        real()
    if args.only != "rig":
        synthetic(args.seeds, args.views, board, design, args.noise_only)
    if args.only != "intrinsics":
        synthetic_rig(args.seeds, args.positions, max(args.views), board, design)
    print(f"total {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
