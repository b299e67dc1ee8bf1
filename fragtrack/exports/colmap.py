"""A COLMAP text model (``cameras.txt``, ``images.txt``, ``points3D.txt``) of the rig.

The calibrated cameras become COLMAP cameras: ``OPENCV`` (fx, fy, cx, cy, k1, k2, p1, p2) when
the Brown model's k3 is zero, else ``FULL_OPENCV`` with k3 and k4 = k5 = k6 = 0, which is the
same five-term Brown model exactly: nothing is dropped. Each (camera, frame) with detections
is an image posed by the camera's ``cam_from_rig`` (the rig frame is COLMAP's world); its 2D
points are the frame's detection centroids, and every measured track point seen in both
cameras is a 3D point (rig frame, mm: the model's unit is the millimetre) observed by the
two. COLMAP's pixel coordinates put (0, 0) at the top-left *corner* of the image, so OpenCV's
pixel centres and principal point move by +0.5 px.

A rotating fragment reconstructed by Structure-from-Motion gets a model of its own
(:func:`sfm_model`): COLMAP's world is the fragment's object frame (that of its mesh), each
registered frame an image of the SfM camera posed by ``cam_from_rig ∘ rig_from_object``, as if
the camera had moved around the still fragment, and the 3D points are the carved mesh's
vertices (without tracks: the store keeps the poses and the mesh, not SfM's feature matches).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from fragtrack.exports.coco import default_file_name
from fragtrack.records import Camera, Rig

_CORNER = 0.5
_GREY = "128 128 128"


def camera_line(camera_index: int, camera: Camera) -> str:
    """The ``cameras.txt`` line of one camera (OPENCV, or FULL_OPENCV when k3 is not zero)."""
    k1, k2, p1, p2, k3 = (float(value) for value in camera.dist)
    params = [camera.fx, camera.fy, camera.cx + _CORNER, camera.cy + _CORNER, k1, k2, p1, p2]
    model = "OPENCV"
    if k3 != 0.0:
        model = "FULL_OPENCV"
        params += [k3, 0.0, 0.0, 0.0]
    values = " ".join(repr(float(value)) for value in params)
    return f"{camera_index} {model} {camera.width} {camera.height} {values}"


def _pose(camera: Camera) -> str:
    x, y, z, w = Rotation.from_matrix(camera.rotation_cam_from_rig).as_quat()
    t = camera.translation_cam_from_rig_mm
    return " ".join(repr(float(value)) for value in (w, x, y, z, *t))


def _reprojection(points: pd.DataFrame) -> dict[tuple[int, int, int], float]:
    mean = points[["reprojection_a_px", "reprojection_b_px"]].mean(axis=1)
    keys = zip(points["frame"], points["detection_id_a"], points["detection_id_b"], strict=True)
    return {
        (int(f), int(a), int(b)): float(e)
        for (f, a, b), e in zip(keys, mean, strict=True)
        if np.isfinite(e)
    }


def colmap_model(
    rig: Rig,
    detections: pd.DataFrame,
    tracks: pd.DataFrame,
    points: pd.DataFrame,
    *,
    camera_ids: tuple[str, str],
    file_name: Callable[[str, int], str] = default_file_name,
) -> dict[str, str]:
    """The three text files of the model, by file name.

    Parameters
    ----------
    rig : Rig
        The calibrated cameras.
    detections, tracks, points : DataFrame
        The experiment's tables (``points`` gives each 3D point's reprojection error).
    camera_ids : (str, str)
        The pair's cameras in track order (``detection_id_a`` is in the first).
    file_name : callable
        ``(camera_id, frame) -> str``: each image's name.
    """
    cameras = {camera.camera_id: camera for camera in rig.cameras}
    camera_index = {camera_id: i for i, camera_id in enumerate(cameras, 1)}
    lines_cameras = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cameras)}",
        *(camera_line(camera_index[cid], camera) for cid, camera in cameras.items()),
    ]
    order = detections[detections["camera_id"].isin(list(cameras))].sort_values(
        ["camera_id", "frame", "detection_id"], kind="stable"
    )
    image_of: dict[tuple[str, int], int] = {}
    point2d_of: dict[tuple[str, int, int], int] = {}
    image_points: dict[int, list[tuple[float, float, int]]] = {}
    for row in order[["camera_id", "frame", "detection_id", "u_px", "v_px"]].itertuples(
        index=False
    ):
        key = (str(row.camera_id), int(row.frame))
        image_id = image_of.setdefault(key, len(image_of) + 1)
        listed = image_points.setdefault(image_id, [])
        point2d_of[(*key, int(row.detection_id))] = len(listed)
        listed.append((float(row.u_px) + _CORNER, float(row.v_px) + _CORNER, -1))
    errors = _reprojection(points)
    lines_points = []
    measured = tracks[(tracks["detection_id_a"] >= 0) & (tracks["detection_id_b"] >= 0)]
    measured = measured.sort_values(["track_id", "frame"], kind="stable")
    for row in measured.itertuples(index=False):
        xyz = np.array([row.x_raw_mm, row.y_raw_mm, row.z_raw_mm], dtype=np.float64)
        if not np.all(np.isfinite(xyz)):
            continue
        seen = []
        for camera_id, det in zip(
            camera_ids, (row.detection_id_a, row.detection_id_b), strict=True
        ):
            key = (camera_id, int(row.frame), int(det))
            image_id = image_of.get(key[:2])
            index = point2d_of.get(key)
            if image_id is None or index is None or image_points[image_id][index][2] != -1:
                continue  # a 2D point observes one 3D point (a merged blob: the first track)
            seen.append((image_id, index))
        if len(seen) < 2:
            continue
        point_id = len(lines_points) + 1
        for image_id, index in seen:
            u, v, _ = image_points[image_id][index]
            image_points[image_id][index] = (u, v, point_id)
        error = errors.get((int(row.frame), int(row.detection_id_a), int(row.detection_id_b)), 0.0)
        track = " ".join(f"{image_id} {index}" for image_id, index in seen)
        coordinates = " ".join(repr(float(value)) for value in xyz)
        lines_points.append(f"{point_id} {coordinates} {_GREY} {error!r} {track}")
    lines_images = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(image_of)}",
    ]
    for (camera_id, frame), image_id in image_of.items():
        pose = _pose(cameras[camera_id])
        name = file_name(camera_id, frame)
        lines_images.append(f"{image_id} {pose} {camera_index[camera_id]} {name}")
        lines_images.append(
            " ".join(f"{u!r} {v!r} {point_id}" for u, v, point_id in image_points[image_id])
        )
    header = [
        "# 3D point list with one line of data per point:",
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
        f"# Number of points: {len(lines_points)}",
    ]
    return {
        "cameras.txt": "\n".join(lines_cameras) + "\n",
        "images.txt": "\n".join(lines_images) + "\n",
        "points3D.txt": "\n".join([*header, *lines_points]) + "\n",
    }


_MAX_MESH_POINTS = 5000


def sfm_model(
    camera: Camera,
    poses: pd.DataFrame,
    vertices_mm: np.ndarray,
    *,
    file_name: Callable[[str, int], str] = default_file_name,
) -> dict[str, str]:
    """The three text files of one rotating fragment's SfM model, by file name.

    Parameters
    ----------
    camera : Camera
        The camera whose images SfM registered.
    poses : DataFrame
        The fragment's :data:`~fragtrack.schema.SFM_POSES` rows.
    vertices_mm : (N, 3) ndarray
        The carved mesh's vertices in its object frame (mm); at most 5000, evenly picked, are
        written.
    file_name : callable
        ``(camera_id, frame) -> str``: each image's name.
    """
    vertices = np.asarray(vertices_mm, dtype=np.float64)
    if len(vertices) > _MAX_MESH_POINTS:
        vertices = vertices[np.linspace(0, len(vertices) - 1, _MAX_MESH_POINTS).astype(int)]
    lines_images = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(poses)}",
    ]
    ordered = poses.sort_values("frame", kind="stable")
    for image_id, row in enumerate(ordered.itertuples(index=False), 1):
        rig_from_object = Rotation.from_quat([row.qx, row.qy, row.qz, row.qw]).as_matrix()
        rotation = camera.rotation_cam_from_rig @ rig_from_object
        centre = np.array([row.tx_mm, row.ty_mm, row.tz_mm])
        translation = camera.rotation_cam_from_rig @ centre + camera.translation_cam_from_rig_mm
        x, y, z, w = Rotation.from_matrix(rotation).as_quat()
        pose = " ".join(repr(float(v)) for v in (w, x, y, z, *translation))
        lines_images.append(f"{image_id} {pose} 1 {file_name(camera.camera_id, int(row.frame))}")
        lines_images.append("")
    points = [
        f"{index} {x!r} {y!r} {z!r} {_GREY} 0.0"
        for index, (x, y, z) in enumerate(vertices.tolist(), 1)
    ]
    return {
        "cameras.txt": "\n".join(
            [
                "# Camera list with one line of data per camera:",
                "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
                "# Number of cameras: 1",
                camera_line(1, camera),
            ]
        )
        + "\n",
        "images.txt": "\n".join(lines_images) + "\n",
        "points3D.txt": "\n".join(
            [
                "# 3D point list with one line of data per point:",
                "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
                f"# Number of points: {len(points)}",
                *points,
            ]
        )
        + "\n",
    }
