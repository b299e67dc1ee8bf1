"""Correspondence of detections between two cameras by epipolar geometry.

For every frame, each pair (detection i of camera a, detection j of camera b) gets

* the **symmetric epipolar distance** of the centroids: the mean of the distance of ``u_b`` to
  the epipolar line ``F u_a`` and of ``u_a`` to ``Fᵀ u_b``, in undistorted pixels;
* an **extent consistency** term that is exact for any rig, shape and depth. All epipolar
  planes contain the baseline; a camera's silhouette of an object covers exactly the epipolar
  lines whose planes cut the object, so *both* silhouettes span the same interval of the pencil
  of epipolar planes (the two tangent planes touch the object at its frontier points). Each
  silhouette's interval of plane angles about the baseline is measured from its contour, and
  the term is ``1 − IoU`` of the two intervals. (For a 90° rig an image-space size ratio is not
  invariant: the two views see different faces at different depths; this interval is.)

The cost ``d_sym / epipolar_scale_px + extent_weight · (1 − IoU)`` is minimized globally per
frame with the Hungarian algorithm (:func:`scipy.optimize.linear_sum_assignment`) over the pairs
inside the gate (``d_sym ≤ max_epipolar_px`` and ``IoU ≥ min_extent_iou``); pairs outside the
gate are never forced. Results are flagged, not hidden: a detection without a partner is a
``single_view`` row, a pair for which another in-gate candidate costs at most
``ambiguity_margin`` more is ``ambiguous``, and frames where the two cameras saw different
numbers of detections carry ``unequal_counts``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from fragtrack import camera as cam
from fragtrack.config import StereoConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera
from fragtrack.schema import MATCHES, from_records
from fragtrack.segmentation.contours import contour_from_flat

_OUT_OF_GATE = 1e9
_NEEDED_COLUMNS = ("camera_id", "frame", "t_s", "detection_id", "u_px", "v_px")


@dataclass(frozen=True)
class EpipolarPencil:
    """The pencil of epipolar planes of two cameras, parameterized by an angle.

    Attributes
    ----------
    origin : (3,) ndarray
        Projection centre of camera a (rig frame, mm).
    baseline : (3,) ndarray
        Unit vector from camera a's centre to camera b's.
    e1, e2 : (3,) ndarray
        Orthonormal basis of the plane normal to the baseline.
    """

    origin: np.ndarray
    baseline: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @classmethod
    def of(cls, cam_a: Camera, cam_b: Camera) -> EpipolarPencil:
        baseline = cam_b.center_rig_mm - cam_a.center_rig_mm
        length = np.linalg.norm(baseline)
        if length == 0:
            raise GeometryError("the two cameras share a projection centre: no epipolar geometry")
        baseline = baseline / length
        helper = np.eye(3)[np.argmin(np.abs(baseline))]
        e1 = np.cross(baseline, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(baseline, e1)
        return cls(cam_a.center_rig_mm, baseline, e1, e2)

    def angles(self, camera: Camera, uv: np.ndarray) -> np.ndarray:
        """(N,) angle (rad) of the epipolar plane through each (N, 2) distorted pixel.

        The plane through both centres and a point X has the normal ``baseline × (X − C)``,
        the same for either centre C, hence the same angle in both cameras.
        """
        _, directions = cam.unproject(camera, uv)
        normals = np.cross(self.baseline, directions)
        return np.arctan2(normals @ self.e2, normals @ self.e1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _outline_points(detections: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Convex-hull vertices of every detection's contour (or its box), and their owners."""
    points, owners = [], []
    for index, (flat, u0, v0, u1, v1) in enumerate(
        zip(
            detections["contour_uv_px"],
            detections["bbox_u0"],
            detections["bbox_v0"],
            detections["bbox_u1"],
            detections["bbox_v1"],
            strict=True,
        )
    ):
        contour = contour_from_flat(flat)
        if len(contour) >= 3:
            hull = cv2.convexHull(contour.astype(np.float32))[:, 0, :].astype(np.float64)
        else:
            hull = np.array(
                [
                    [u0 - 0.5, v0 - 0.5],
                    [u1 + 0.5, v0 - 0.5],
                    [u1 + 0.5, v1 + 0.5],
                    [u0 - 0.5, v1 + 0.5],
                ],
                dtype=np.float64,
            )
        points.append(hull)
        owners.append(np.full(len(hull), index))
    if not points:
        return np.empty((0, 2)), np.empty(0, dtype=np.int64)
    return np.concatenate(points), np.concatenate(owners)


def plane_intervals(
    pencil: EpipolarPencil, camera: Camera, detections: pd.DataFrame
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Epipolar-plane angle of each detection's centroid and the interval its silhouette spans.

    Parameters
    ----------
    pencil : EpipolarPencil
    camera : Camera
        The camera of all ``detections``.
    detections : pandas.DataFrame
        Rows of the detections table (any frames).

    Returns
    -------
    center, low, high : (N,) ndarray
        Angles in rad; ``low`` and ``high`` are unwrapped around ``center`` (``low ≤ center ≤
        high`` for a convex silhouette).
    """
    n = len(detections)
    if n == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    center = pencil.angles(camera, detections[["u_px", "v_px"]].to_numpy(dtype=np.float64))
    points, owners = _outline_points(detections)
    relative = _wrap(pencil.angles(camera, points) - center[owners])
    low = np.full(n, np.inf)
    high = np.full(n, -np.inf)
    np.minimum.at(low, owners, relative)
    np.maximum.at(high, owners, relative)
    return center, center + low, center + high


def _interval_iou(
    low_a: np.ndarray, high_a: np.ndarray, low_b: np.ndarray, high_b: np.ndarray
) -> np.ndarray:
    overlap = np.minimum(high_a, high_b) - np.maximum(low_a, low_b)
    union = np.maximum(high_a, high_b) - np.minimum(low_a, low_b)
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, np.maximum(overlap, 0.0) / union, 0.0)
    return iou


def epipolar_distances(
    fundamental: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-epipolar-line distances for every pair of undistorted pixels.

    Parameters
    ----------
    fundamental : (3, 3) ndarray
        With ``ub^T F ua = 0``.
    uv_a : (N, 2) ndarray
    uv_b : (M, 2) ndarray

    Returns
    -------
    dist_a, dist_b : (N, M) ndarray
        ``dist_a[i, j]``: ``uv_a[i]`` to the line ``Fᵀ uv_b[j]`` in image a; ``dist_b[i, j]``:
        ``uv_b[j]`` to the line ``F uv_a[i]`` in image b (pixels).
    """
    ha = np.column_stack([uv_a, np.ones(len(uv_a))])
    hb = np.column_stack([uv_b, np.ones(len(uv_b))])
    lines_b = ha @ fundamental.T  # (N, 3): F ua
    lines_a = hb @ fundamental  # (M, 3): Fᵀ ub
    algebraic = ha @ fundamental.T @ hb.T  # (N, M): ub^T F ua
    dist_b = np.abs(algebraic) / np.linalg.norm(lines_b[:, :2], axis=1)[:, None]
    dist_a = np.abs(algebraic) / np.linalg.norm(lines_a[:, :2], axis=1)[None, :]
    return dist_a, dist_b


def _check_detections(detections: pd.DataFrame) -> None:
    missing = [c for c in _NEEDED_COLUMNS if c not in detections.columns]
    if missing:
        raise InputError(
            f"lacks columns {missing}", field="detections", expected="the detections table"
        )


def match_detections(
    detections: pd.DataFrame,
    cam_a: Camera,
    cam_b: Camera,
    config: StereoConfig,
    *,
    experiment_id: str | None = None,
) -> pd.DataFrame:
    """Pair the detections of two cameras frame by frame.

    Parameters
    ----------
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` table with rows of both cameras (other
        cameras' rows are ignored).
    cam_a, cam_b : Camera
        The two cameras (their ``camera_id`` selects the rows).
    config : StereoConfig
    experiment_id : str, optional
        Written into every row; by default taken from the detections.

    Returns
    -------
    pandas.DataFrame
        The :data:`~fragtrack.schema.MATCHES` table, ordered by frame; in a frame first the
        pairs (by detection in a), then camera a's and camera b's single-view detections.
    """
    _check_detections(detections)
    if cam_a.camera_id == cam_b.camera_id:
        raise InputError("names the same camera twice", field="cam_b")
    if experiment_id is None:
        ids = detections["experiment_id"].unique() if "experiment_id" in detections else []
        experiment_id = str(ids[0]) if len(ids) else ""
    fundamental = cam.fundamental_matrix(cam_a, cam_b)
    pencil = EpipolarPencil.of(cam_a, cam_b)
    per_camera = {}
    for camera in (cam_a, cam_b):
        rows = detections[detections["camera_id"] == camera.camera_id]
        rows = rows.sort_values(["frame", "detection_id"], kind="stable").reset_index(drop=True)
        undistorted = cam.undistort_points(camera, rows[["u_px", "v_px"]].to_numpy(np.float64))
        _, low, high = plane_intervals(pencil, camera, rows)
        per_camera[camera.camera_id] = (rows, undistorted, low, high)
    rows_a, und_a, low_a, high_a = per_camera[cam_a.camera_id]
    rows_b, und_b, low_b, high_b = per_camera[cam_b.camera_id]
    groups_a = rows_a.groupby("frame").indices
    groups_b = rows_b.groupby("frame").indices
    records: list[dict[str, object]] = []
    for frame in sorted(set(groups_a) | set(groups_b)):
        ia = groups_a.get(frame, np.empty(0, dtype=np.int64))
        ib = groups_b.get(frame, np.empty(0, dtype=np.int64))
        t_s = float((rows_a if len(ia) else rows_b)["t_s"].iloc[(ia if len(ia) else ib)[0]])
        base = {
            "experiment_id": experiment_id,
            "frame": int(frame),
            "t_s": t_s,
            "camera_id_a": cam_a.camera_id,
            "camera_id_b": cam_b.camera_id,
            "unequal_counts": len(ia) != len(ib),
        }
        records.extend(
            _match_frame(
                base,
                fundamental,
                (rows_a.iloc[ia], und_a[ia], low_a[ia], high_a[ia]),
                (rows_b.iloc[ib], und_b[ib], low_b[ib], high_b[ib]),
                config,
            )
        )
    return from_records(records, MATCHES)


def _match_frame(
    base: dict[str, object],
    fundamental: np.ndarray,
    side_a: tuple[pd.DataFrame, np.ndarray, np.ndarray, np.ndarray],
    side_b: tuple[pd.DataFrame, np.ndarray, np.ndarray, np.ndarray],
    config: StereoConfig,
) -> list[dict[str, object]]:
    rows_a, und_a, low_a, high_a = side_a
    rows_b, und_b, low_b, high_b = side_b
    ids_a = rows_a["detection_id"].to_numpy()
    ids_b = rows_b["detection_id"].to_numpy()
    n_a, n_b = len(ids_a), len(ids_b)
    out: list[dict[str, object]] = []
    matched_a: set[int] = set()
    matched_b: set[int] = set()
    if n_a and n_b:
        dist_a, dist_b = epipolar_distances(fundamental, und_a, und_b)
        d_sym = 0.5 * (dist_a + dist_b)
        iou = _interval_iou(low_a[:, None], high_a[:, None], low_b[None, :], high_b[None, :])
        cost = d_sym / config.epipolar_scale_px + config.extent_weight * (1.0 - iou)
        inside = (d_sym <= config.max_epipolar_px) & (iou >= config.min_extent_iou)
        gated = np.where(inside, cost, _OUT_OF_GATE)
        for i, j in zip(*linear_sum_assignment(gated), strict=True):
            if not inside[i, j]:
                continue
            matched_a.add(int(i))
            matched_b.add(int(j))
            rivals_row = inside[i] & (cost[i] <= cost[i, j] + config.ambiguity_margin)
            rivals_col = inside[:, j] & (cost[:, j] <= cost[i, j] + config.ambiguity_margin)
            ambiguous = bool(rivals_row.sum() > 1 or rivals_col.sum() > 1)
            out.append(
                {
                    **base,
                    "detection_id_a": int(ids_a[i]),
                    "detection_id_b": int(ids_b[j]),
                    "epipolar_distance_px": float(d_sym[i, j]),
                    "epipolar_distance_a_px": float(dist_a[i, j]),
                    "epipolar_distance_b_px": float(dist_b[i, j]),
                    "extent_iou": float(iou[i, j]),
                    "cost": float(cost[i, j]),
                    "n_candidates": int(inside[i].sum() + inside[:, j].sum() - 1),
                    "status": "ambiguous" if ambiguous else "matched",
                    "ambiguous": ambiguous,
                }
            )
        out.sort(key=lambda row: row["detection_id_a"])
    candidates_a = inside.sum(axis=1) if n_a and n_b else np.zeros(n_a, dtype=int)
    candidates_b = inside.sum(axis=0) if n_a and n_b else np.zeros(n_b, dtype=int)
    single = {
        "epipolar_distance_px": np.nan,
        "epipolar_distance_a_px": np.nan,
        "epipolar_distance_b_px": np.nan,
        "extent_iou": np.nan,
        "cost": np.nan,
        "status": "single_view",
        "ambiguous": False,
    }
    for i in range(n_a):
        if i not in matched_a:
            out.append(
                {
                    **base,
                    **single,
                    "detection_id_a": int(ids_a[i]),
                    "detection_id_b": -1,
                    "n_candidates": int(candidates_a[i]),
                }
            )
    for j in range(n_b):
        if j not in matched_b:
            out.append(
                {
                    **base,
                    **single,
                    "detection_id_a": -1,
                    "detection_id_b": int(ids_b[j]),
                    "n_candidates": int(candidates_b[j]),
                }
            )
    return out
