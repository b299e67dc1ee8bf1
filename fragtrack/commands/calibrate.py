"""``fragtrack calibrate intrinsics IMAGE... | rig EXPERIMENT_DIR``: camera and rig calibration."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fragtrack.board import BoardSpec
from fragtrack.calibration.boards import detect_board, parse_board
from fragtrack.calibration.intrinsics import calibrate_intrinsics
from fragtrack.calibration.report import calibration_report
from fragtrack.calibration.workflow import calibrate_experiment
from fragtrack.errors import ArchiveError
from fragtrack.io.archive import open_experiment
from fragtrack.io.calibration_report import (
    REPORT_FILE,
    read_target_image,
    write_calibration_report,
)
from fragtrack.io.rigfile import read_rig, write_rig
from fragtrack.records import Rig

NAME = "calibrate"
HELP = "calibrate cameras (intrinsics from board images) or an experiment's rig"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="calibrate_command", required=True, metavar="WHAT")
    intrinsics = sub.add_parser(
        "intrinsics",
        help="Brown-model intrinsics of one camera from board images",
        description="Brown-model intrinsics of one camera from board images.",
    )
    intrinsics.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    intrinsics.add_argument(
        "--board",
        required=True,
        help="chessboard:COLSxROWS (inner corners), circles:COLSxROWS, acircles:COLSxROWS or "
        "charuco:COLSxROWS (squares)",
    )
    intrinsics.add_argument(
        "--marker-mm", type=float, help="ChArUco marker side, mm (0.7 × square)"
    )
    intrinsics.add_argument("--dictionary", help="ChArUco cv2.aruco dictionary (DICT_4X4_250)")
    intrinsics.add_argument(
        "--square-mm", required=True, type=float, help="square side or circle spacing, mm"
    )
    intrinsics.add_argument("--json", action="store_true", help="print the result as JSON")
    intrinsics.add_argument("--camera-id", default="cam0", help="id of the camera (cam0)")
    k3 = intrinsics.add_mutually_exclusive_group()
    k3.add_argument("--fix-k3", action="store_true", help="hold k3 at 0")
    k3.add_argument("--free-k3", action="store_true", help="always estimate k3")
    intrinsics.add_argument(
        "--subpix-window", type=int, default=None, help="cornerSubPix half window, px (auto)"
    )
    intrinsics.add_argument("--rig-out", type=Path, help="also write a one-camera rig file")
    intrinsics.add_argument("--report", type=Path, help="write the calibration report here")

    rig = sub.add_parser(
        "rig",
        help="calibrate an experiment from its target images and write its rig file",
        description=(
            "Calibrate every camera of an experiment from its board images and orient the "
            "cameras from the sphere images (or from board images taken by both); write the "
            "rig file and a calibration report."
        ),
    )
    rig.add_argument("experiment", type=Path, metavar="EXPERIMENT_DIR")
    rig.add_argument("--json", action="store_true", help="print the report as JSON")
    rig.add_argument(
        "--out", type=Path, help="rig file to write (default: the experiment's calibration)"
    )
    rig.add_argument(
        "--report", type=Path, help=f"report file (default: beside the rig, {REPORT_FILE})"
    )


def _run_intrinsics(args: argparse.Namespace) -> int:
    board = parse_board(args.board, args.square_mm)
    if board.pattern == "charuco":
        board = BoardSpec(
            "charuco", board.cols, board.rows, board.square_mm, args.marker_mm, args.dictionary
        )
    names = [str(path) for path in args.images]
    images = [read_target_image(path) for path in args.images]
    sizes = {(image.shape[1], image.shape[0]) for image in images}
    if len(sizes) != 1:
        raise ArchiveError(
            f"the images have different sizes {sorted(sizes)}",
            field="IMAGE",
            expected="images of one camera",
        )
    points = [detect_board(image, board, subpix_half_window=args.subpix_window) for image in images]
    fix_k3 = True if args.fix_k3 else (False if args.free_k3 else None)
    result = calibrate_intrinsics(
        points, board, sizes.pop(), names=names, camera_id=args.camera_id, fix_k3=fix_k3
    )
    if args.rig_out is not None:
        write_rig(args.rig_out, Rig(cameras=(result.camera,)))
    if args.report is not None:
        write_calibration_report(
            args.report,
            calibration_report({args.camera_id: result}, sources={"images": names}),
        )
    summary = result.to_dict()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    cam = result.camera
    print(f"camera {cam.camera_id}: {cam.width}x{cam.height}")
    for key in ("fx", "fy", "cx", "cy"):
        print(f"  {key} {getattr(cam, key):.3f} ± {result.std[key]:.3f} px")
    print("  dist k1 k2 p1 p2 k3: " + " ".join(f"{v:.6g}" for v in cam.dist))
    print(f"  RMS {result.rms_px:.4f} px, σ0 {result.sigma0_px:.4f} px, {result.n_points} points")
    for name, value in result.per_view_rms_px.items():
        mark = "  rejected: " + result.rejected[name] if name in result.rejected else ""
        print(f"    {name}: {value:.4f} px{mark}")
    for name, why in result.rejected.items():
        if name not in result.per_view_rms_px:
            print(f"    {name}: rejected: {why}")
    return 0


def _run_rig(args: argparse.Namespace) -> int:
    experiment = open_experiment(args.experiment, require_calibration=False)
    board = experiment.targets.board
    spheres = experiment.targets.spheres
    prior = {}
    for cam in experiment.cameras:
        if (
            not cam.board_images
            and cam.calibration_path is not None
            and cam.calibration_path.is_file()
        ):
            prior[cam.camera_id] = read_rig(cam.calibration_path).camera(cam.camera_id)
    board_images = {
        cam.camera_id: [(path.name, read_target_image(path)) for path in cam.board_images]
        for cam in experiment.cameras
    }
    sphere_images = {
        cam.camera_id: [(path.name, read_target_image(path)) for path in cam.sphere_images]
        for cam in experiment.cameras
    }
    result = calibrate_experiment(
        experiment.camera_ids,
        {cam.camera_id: (cam.source.width, cam.source.height) for cam in experiment.cameras},
        board=board,
        board_images=board_images,
        sphere_images=sphere_images,
        sphere_diameter_mm=None if spheres is None else spheres.diameter_mm,
        sphere_layout_mm=None if spheres is None else spheres.centres_mm,
        prior=prior,
    )
    rig_path = args.out or experiment.calibration_path or experiment.folder / "rig.yaml"
    write_rig(rig_path, result.rig)
    report_path = args.report or Path(rig_path).parent / REPORT_FILE
    report = calibration_report(
        result.intrinsics,
        result.orientations,
        sources={"experiment": str(experiment.folder), "rig_file": str(rig_path)},
    )
    write_calibration_report(report_path, report)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"rig file: {rig_path}")
    print(f"report: {report_path}")
    for cid, res in result.intrinsics.items():
        print(
            f"  {cid}: fx {res.camera.fx:.2f} fy {res.camera.fy:.2f} cx {res.camera.cx:.2f} "
            f"cy {res.camera.cy:.2f}  RMS {res.rms_px:.3f} px  rejected {list(res.rejected)}"
        )
    for cid, res in result.orientations.items():
        print(
            f"  {cid} from {res.method}: epipolar RMS {res.epipolar_rms_px:.4f} px, "
            f"baseline {res.scale.get('baseline_mm', float('nan')):.3f} mm"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.calibrate_command == "intrinsics":
        return _run_intrinsics(args)
    return _run_rig(args)
