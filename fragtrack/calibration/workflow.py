"""One experiment's calibration from its target images: intrinsics per camera, then the rig.

Arrays in, records out (the command reads the files and writes the results):

- every camera with board images is calibrated from them (:func:`calibrate_intrinsics`); a
  camera without board images keeps the intrinsics it was given (``prior``);
- camera ``i ≥ 1`` is oriented against camera 0 from the sphere images when both cameras have
  them (the paper's method), otherwise from board images that both took at the same time
  (``cv2.stereoCalibrate``, images paired by file name).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fragtrack.board import BoardSpec
from fragtrack.calibration.boards import detect_board
from fragtrack.calibration.intrinsics import IntrinsicCalibration, calibrate_intrinsics
from fragtrack.calibration.rig import RigCalibration, calibrate_rig_from_spheres
from fragtrack.calibration.rig_boards import calibrate_rig_from_boards
from fragtrack.calibration.spheres import detect_spheres
from fragtrack.errors import CalibrationError
from fragtrack.records import Camera, Rig

NamedImages = Sequence[tuple[str, np.ndarray]]
MAX_BOARD_EPIPOLAR_RMS_PX = 3.0
"""Board pairs that disagree more than this were not taken simultaneously."""


@dataclass(frozen=True, eq=False)
class ExperimentCalibration:
    """The rig of an experiment and how it was obtained."""

    rig: Rig
    intrinsics: dict[str, IntrinsicCalibration]
    orientations: dict[str, RigCalibration]


def _pair_names(a: Sequence[str], b: Sequence[str], what: str) -> list[tuple[int, int]]:
    common = [name for name in a if name in set(b)]
    if common:
        return [(list(a).index(n), list(b).index(n)) for n in common]
    if len(a) == len(b):
        return [(i, i) for i in range(len(a))]
    raise CalibrationError(
        f"cannot pair the {what} images of two cameras: no common file names and "
        f"{len(a)} against {len(b)} images"
    )


def calibrate_experiment(
    camera_ids: Sequence[str],
    image_sizes: Mapping[str, tuple[int, int]],
    *,
    board: BoardSpec | None,
    board_images: Mapping[str, NamedImages],
    sphere_images: Mapping[str, NamedImages],
    sphere_diameter_mm: float | None,
    sphere_layout_mm: np.ndarray | None = None,
    prior: Mapping[str, Camera] | None = None,
    pixel_sizes_mm: Mapping[str, float | None] | None = None,
) -> ExperimentCalibration:
    """Calibrate every camera and orient them all in camera 0's frame.

    Parameters
    ----------
    camera_ids : sequence of str
        Cameras in rig order; the first defines the rig frame.
    image_sizes : mapping of str to (int, int)
        ``(width, height)`` per camera.
    board : BoardSpec, optional
        The board of the board images.
    board_images, sphere_images : mapping of str to sequence of (name, (H, W) ndarray)
        Target images per camera.
    sphere_diameter_mm : float, optional
        Diameter of the spheres.
    sphere_layout_mm : (n, 3) ndarray, optional
        Sphere centres in the target frame (scale from the layout).
    prior : mapping of str to Camera, optional
        Intrinsics of cameras that have no board images.
    pixel_sizes_mm : mapping of str to float, optional
        Pixel pitch per camera, copied to the records.
    """
    prior = dict(prior or {})
    pixel_sizes = dict(pixel_sizes_mm or {})
    intrinsics: dict[str, IntrinsicCalibration] = {}
    cameras: dict[str, Camera] = {}
    detections: dict[str, dict[str, np.ndarray | None]] = {}
    for cid in camera_ids:
        images = list(board_images.get(cid, ()))
        if images and board is not None:
            points = {name: detect_board(image, board) for name, image in images}
            result = calibrate_intrinsics(
                list(points.values()),
                board,
                image_sizes[cid],
                names=list(points),
                camera_id=cid,
                pixel_size_mm=pixel_sizes.get(cid),
            )
            intrinsics[cid] = result
            cameras[cid] = result.camera
            detections[cid] = {
                name: (None if name in result.rejected else pts) for name, pts in points.items()
            }
        elif cid in prior:
            cameras[cid] = prior[cid].with_pose(np.eye(3), np.zeros(3))
        else:
            raise CalibrationError(
                f"camera {cid!r} has no board images"
                + ("" if board is not None else " (or no board in targets)")
                + " and no earlier calibration: its intrinsics are unknown"
            )
    reference = camera_ids[0]
    posed = [cameras[reference].with_pose(np.eye(3), np.zeros(3))]
    orientations: dict[str, RigCalibration] = {}
    for cid in camera_ids[1:]:
        spheres0 = list(sphere_images.get(reference, ()))
        spheres1 = list(sphere_images.get(cid, ()))
        if spheres0 and spheres1 and sphere_diameter_mm:
            pairs = _pair_names([n for n, _ in spheres0], [n for n, _ in spheres1], "sphere")
            observations = [
                (
                    detect_spheres(spheres0[i][1], cameras[reference]),
                    detect_spheres(spheres1[j][1], cameras[cid]),
                )
                for i, j in pairs
            ]
            result = calibrate_rig_from_spheres(
                cameras[reference],
                cameras[cid],
                observations,
                sphere_diameter_mm,
                layout_mm=sphere_layout_mm,
            )
        elif board is not None and reference in detections and cid in detections:
            names0, names1 = list(detections[reference]), list(detections[cid])
            pairs = _pair_names(names0, names1, "board")
            result = calibrate_rig_from_boards(
                cameras[reference],
                cameras[cid],
                board,
                [detections[reference][names0[i]] for i, _ in pairs],
                [detections[cid][names1[j]] for _, j in pairs],
                names=[names0[i] for i, _ in pairs],
            )
            if result.epipolar_rms_px > MAX_BOARD_EPIPOLAR_RMS_PX:
                raise CalibrationError(
                    f"the board images of {reference!r} and {cid!r} paired by file name do not "
                    f"share one epipolar geometry (RMS {result.epipolar_rms_px:.2f} px > "
                    f"{MAX_BOARD_EPIPOLAR_RMS_PX} px): were they taken at the same time? "
                    "Orient the rig from sphere images instead"
                )
        else:
            raise CalibrationError(
                f"nothing to orient camera {cid!r} against {reference!r}: neither sphere images "
                "(with targets.spheres) nor board images in both cameras"
            )
        orientations[cid] = result
        posed.append(result.rig.cameras[1])
    return ExperimentCalibration(
        rig=Rig(cameras=tuple(posed)), intrinsics=intrinsics, orientations=orientations
    )
