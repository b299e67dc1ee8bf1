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

Fragments that touch or overlap in one view merge into one blob there while the other view
sees them apart; the assignment then leaves them unpaired (the blob's centroid is on neither's
epipolar line). The same invariant finds them: a lone detection whose interval of epipolar
planes lies inside a clearly wider interval of a blob of the other view is paired with the
part of that blob between its own two tangent planes (status ``split``, the part's centroid in
``u_b_px, v_b_px`` or ``u_a_px, v_a_px``). Where the merged fragments' intervals overlap, the
shared part counts for both, so a split point is less accurate than a matched one.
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
from fragtrack.segmentation.contours import contour_from_flat, polygon_area, polygon_centroid

_OUT_OF_GATE = 1e9
_BAND_VERTICES = 256
SPLIT_COVERAGE = 0.9
"""A lone detection's pencil interval must lie this much inside a merged blob's interval ..."""
SPLIT_EXPLAINED = 0.9
"""... and, with the other detections of its view inside that interval, span it (IoU) ..."""
SPLIT_ALONE = 0.97
"""... while those others alone do not."""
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
        return self._angles_of(directions)

    def angles_undistorted(self, camera: Camera, uv_undistorted: np.ndarray) -> np.ndarray:
        """As :meth:`angles`, for (N, 2) pixels already free of lens distortion."""
        xy = (np.asarray(uv_undistorted, dtype=np.float64) - [camera.cx, camera.cy]) / [
            camera.fx,
            camera.fy,
        ]
        directions = np.column_stack([xy, np.ones(len(xy))]) @ camera.rotation_cam_from_rig
        return self._angles_of(directions)

    def _angles_of(self, directions: np.ndarray) -> np.ndarray:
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


@dataclass(frozen=True)
class _Side:
    """One camera's detections of one frame, with what matching needs."""

    camera: Camera
    rows: pd.DataFrame
    distorted: np.ndarray
    undistorted: np.ndarray
    low: np.ndarray
    high: np.ndarray

    @property
    def ids(self) -> np.ndarray:
        return self.rows["detection_id"].to_numpy()

    @property
    def area(self) -> np.ndarray:
        if "area_px" not in self.rows:
            return np.zeros(len(self.rows))
        return np.maximum(self.rows["area_px"].to_numpy(np.float64), 0.0)

    def uv(self, index: int) -> tuple[float, float]:
        return float(self.distorted[index, 0]), float(self.distorted[index, 1])

    def split_border(self) -> tuple[_Side, _Side]:
        """(detections off the border, detections touching it)."""
        if "touches_border" not in self.rows:
            return self, self.take(np.empty(0, dtype=np.int64))
        border = self.rows["touches_border"].to_numpy(bool)
        return self.take(np.flatnonzero(~border)), self.take(np.flatnonzero(border))

    def take(self, index: np.ndarray) -> _Side:
        return _Side(
            self.camera,
            self.rows.iloc[index],
            self.distorted[index],
            self.undistorted[index],
            self.low[index],
            self.high[index],
        )


def _clip_by(
    polygon: np.ndarray, values: np.ndarray, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sutherland–Hodgman: the part of a polygon where ``values ≥ 0`` (linear along edges).

    Returns the clipped polygon's vertices and their (interpolated) plane angles.
    """
    following = np.roll(values, -1)
    keep = values >= 0
    cross = keep != (following >= 0)
    step = np.where(cross, values / np.where(cross, values - following, 1.0), 0.0)
    crossing = polygon + step[:, None] * (np.roll(polygon, -1, axis=0) - polygon)
    crossing_angles = angles + step * (np.roll(angles, -1) - angles)
    points = np.stack([polygon, crossing], axis=1).reshape(-1, 2)
    point_angles = np.stack([angles, crossing_angles], axis=1).reshape(-1)
    valid = np.stack([keep, cross], axis=1).reshape(-1)
    return points[valid], point_angles[valid]


def band_centroid(
    pencil: EpipolarPencil, camera: Camera, contour: np.ndarray, low: float, high: float
) -> np.ndarray | None:
    """Centroid (distorted px) of the part of a silhouette between two epipolar planes.

    Parameters
    ----------
    pencil : EpipolarPencil
    camera : Camera
        The camera of ``contour``.
    contour : (M, 2) ndarray
        Closed contour, distorted pixels.
    low, high : float
        Plane angles (rad, unwrapped like :func:`plane_intervals`) bounding the band.

    Returns
    -------
    (2,) ndarray or None
        None when less than a pixel of area lies in the band. Clipping is done in undistorted
        pixels, where the planes' traces are straight lines.
    """
    if len(contour) < 3:
        return None
    if len(contour) > _BAND_VERTICES:  # ~1 px vertex spacing: a coarser polygon will do
        contour = contour[:: -(-len(contour) // _BAND_VERTICES)]
    polygon = cam.undistort_points(camera, contour)
    center = 0.5 * (low + high)
    angles = center + _wrap(pencil.angles_undistorted(camera, polygon) - center)
    polygon, angles = _clip_by(polygon, angles - low, angles)
    if len(polygon) < 3:
        return None
    polygon, _ = _clip_by(polygon, high - angles, angles)
    if len(polygon) < 3 or polygon_area(polygon) < 1.0:
        return None
    return cam.distort_points(camera, polygon_centroid(polygon)[None, :])[0]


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
        pairs (by detection in a), then the split rows, then camera a's and camera b's
        single-view detections.
    """
    _check_detections(detections)
    if cam_a.camera_id == cam_b.camera_id:
        raise InputError("names the same camera twice", field="cam_b")
    if experiment_id is None:
        ids = detections["experiment_id"].unique() if "experiment_id" in detections else []
        experiment_id = str(ids[0]) if len(ids) else ""
    fundamental = cam.fundamental_matrix(cam_a, cam_b)
    pencil = EpipolarPencil.of(cam_a, cam_b)
    sides = {}
    for camera in (cam_a, cam_b):
        rows = detections[detections["camera_id"] == camera.camera_id]
        rows = rows.sort_values(["frame", "detection_id"], kind="stable").reset_index(drop=True)
        distorted = rows[["u_px", "v_px"]].to_numpy(np.float64)
        undistorted = cam.undistort_points(camera, distorted)
        _, low, high = plane_intervals(pencil, camera, rows)
        sides[camera.camera_id] = _Side(camera, rows, distorted, undistorted, low, high)
    side_a, side_b = sides[cam_a.camera_id], sides[cam_b.camera_id]
    groups_a = side_a.rows.groupby("frame").indices
    groups_b = side_b.rows.groupby("frame").indices
    none = np.empty(0, dtype=np.int64)
    records: list[dict[str, object]] = []
    for frame in sorted(set(groups_a) | set(groups_b)):
        ia, ib = groups_a.get(frame, none), groups_b.get(frame, none)
        t_s = float((side_a if len(ia) else side_b).rows["t_s"].iloc[(ia if len(ia) else ib)[0]])
        base = {
            "experiment_id": experiment_id,
            "frame": int(frame),
            "t_s": t_s,
            "camera_id_a": cam_a.camera_id,
            "camera_id_b": cam_b.camera_id,
            "unequal_counts": len(ia) != len(ib),
        }
        frame_a, frame_b = side_a.take(ia), side_b.take(ib)
        if not config.pair_border_detections:
            frame_a, border_a = frame_a.split_border()
            frame_b, border_b = frame_b.split_border()
            records.extend(_lone_rows(base, border_a, "a", "border"))
            records.extend(_lone_rows(base, border_b, "b", "border"))
        records.extend(_match_frame(base, fundamental, pencil, frame_a, frame_b, config))
    return from_records(records, MATCHES)


def _lone_rows(
    base: dict[str, object], side: _Side, which: str, status: str, counts: np.ndarray | None = None
) -> list[dict[str, object]]:
    """Rows of detections of one camera that have no partner."""
    rows = []
    for index in range(len(side.ids)):
        u, v = side.uv(index)
        uv_a = (u, v) if which == "a" else (np.nan, np.nan)
        uv_b = (u, v) if which == "b" else (np.nan, np.nan)
        rows.append(
            {
                **base,
                **_NO_PAIR,
                "detection_id_a": int(side.ids[index]) if which == "a" else -1,
                "detection_id_b": int(side.ids[index]) if which == "b" else -1,
                "u_a_px": uv_a[0],
                "v_a_px": uv_a[1],
                "u_b_px": uv_b[0],
                "v_b_px": uv_b[1],
                "n_candidates": 0 if counts is None else int(counts[index]),
                "status": status,
            }
        )
    return rows


_NO_PAIR = {
    "epipolar_distance_px": np.nan,
    "epipolar_distance_a_px": np.nan,
    "epipolar_distance_b_px": np.nan,
    "extent_iou": np.nan,
    "cost": np.nan,
    "ambiguous": False,
}


def _explains(side: _Side, i: int, low: float, high: float) -> bool:
    """Whether detection i, with the others of its view inside [low, high], spans that
    interval (IoU ≥ SPLIT_EXPLAINED) while the others alone do not (IoU < SPLIT_ALONE; the
    intervals of one fragment's two views agree to ~0.99): i is part of a merged blob."""
    span = high - low
    inside = np.maximum(np.minimum(side.high, high) - np.maximum(side.low, low), 0.0)
    width = np.maximum(side.high - side.low, 1e-300)
    others = [k for k in np.flatnonzero(inside / width >= 0.5) if k != i]

    def iou(members: list[int]) -> float:
        if not members:
            return 0.0
        lo, hi = side.low[members].min(), side.high[members].max()
        overlap = max(min(hi, high) - max(lo, low), 0.0)
        return overlap / (max(hi, high) - min(lo, low)) if span > 0 else 0.0

    return iou([*others, i]) >= SPLIT_EXPLAINED and iou(others) < SPLIT_ALONE


def _split_rows(
    base: dict[str, object],
    fundamental: np.ndarray,
    pencil: EpipolarPencil,
    side_a: _Side,
    side_b: _Side,
    lonely_a: list[int],
    lonely_b: list[int],
) -> tuple[list[dict[str, object]], set[int], set[int]]:
    """Pair detections left alone with the part of a merged blob of the other view.

    A detection i of one view, left unpaired by the assignment, whose pencil interval lies
    (≥ SPLIT_COVERAGE) inside the interval of a detection j of the other view, and which
    together with its view's other detections inside j explains j's interval when those
    others alone do not, is one of several fragments merged into j there. Its partner centroid
    is that of the part of j between i's two tangent epipolar planes.
    """
    rows: list[dict[str, object]] = []
    used_a: set[int] = set()
    used_b: set[int] = set()
    split_a: set[int] = set()  # lone detections of camera a paired in the first pass
    for mine, other, mine_is_a in ((side_a, side_b, True), (side_b, side_a, False)):
        # A detection already split (or split from) in the first pass takes no further part.
        lonely = lonely_a if mine_is_a else [j for j in lonely_b if j not in used_b]
        for i in lonely:
            width = mine.high[i] - mine.low[i]
            if len(other.ids) == 0 or width <= 0:
                continue
            overlap = np.minimum(mine.high[i], other.high) - np.maximum(mine.low[i], other.low)
            coverage = np.maximum(overlap, 0.0) / width
            candidates = [
                j
                for j in np.flatnonzero(coverage >= SPLIT_COVERAGE)
                if (mine_is_a or j not in split_a)
                and _explains(mine, i, other.low[j], other.high[j])
            ]
            if not candidates:
                continue
            j = int(max(candidates, key=lambda c: coverage[c]))
            contour = contour_from_flat(other.rows["contour_uv_px"].iloc[j])
            uv = band_centroid(pencil, other.camera, contour, mine.low[i], mine.high[i])
            if uv is None:
                continue
            undistorted = cam.undistort_points(other.camera, uv[None, :])
            if mine_is_a:
                dist_a, dist_b = epipolar_distances(fundamental, mine.undistorted[[i]], undistorted)
                ids, uvs = (mine.ids[i], other.ids[j]), (mine.uv(i), tuple(uv))
                used_a.add(i)
                split_a.add(i)
                used_b.add(j)
            else:
                dist_a, dist_b = epipolar_distances(fundamental, undistorted, mine.undistorted[[i]])
                ids, uvs = (other.ids[j], mine.ids[i]), (tuple(uv), mine.uv(i))
                used_b.add(i)
                used_a.add(j)
            rows.append(
                {
                    **base,
                    **_NO_PAIR,
                    "detection_id_a": int(ids[0]),
                    "detection_id_b": int(ids[1]),
                    "u_a_px": uvs[0][0],
                    "v_a_px": uvs[0][1],
                    "u_b_px": uvs[1][0],
                    "v_b_px": uvs[1][1],
                    "epipolar_distance_px": float(0.5 * (dist_a[0, 0] + dist_b[0, 0])),
                    "epipolar_distance_a_px": float(dist_a[0, 0]),
                    "epipolar_distance_b_px": float(dist_b[0, 0]),
                    "extent_iou": float(coverage[j]),
                    "n_candidates": len(candidates),
                    "status": "split",
                }
            )
    return rows, used_a, used_b


def _match_frame(
    base: dict[str, object],
    fundamental: np.ndarray,
    pencil: EpipolarPencil,
    side_a: _Side,
    side_b: _Side,
    config: StereoConfig,
) -> list[dict[str, object]]:
    ids_a, ids_b = side_a.ids, side_b.ids
    n_a, n_b = len(ids_a), len(ids_b)
    out: list[dict[str, object]] = []
    matched_a: set[int] = set()
    matched_b: set[int] = set()
    inside = np.zeros((n_a, n_b), dtype=bool)
    if n_a and n_b:
        dist_a, dist_b = epipolar_distances(fundamental, side_a.undistorted, side_b.undistorted)
        d_sym = 0.5 * (dist_a + dist_b)
        iou = _interval_iou(
            side_a.low[:, None], side_a.high[:, None], side_b.low[None, :], side_b.high[None, :]
        )
        size = np.sqrt(np.minimum(side_a.area[:, None], side_b.area[None, :]))
        scale = config.epipolar_scale_px + config.epipolar_size_fraction * size
        cost = d_sym / scale + config.extent_weight * (1.0 - iou)
        gate = config.max_epipolar_px * scale / config.epipolar_scale_px
        inside = (d_sym <= gate) & (iou >= config.min_extent_iou)
        gated = np.where(inside, cost, _OUT_OF_GATE)
        for i, j in zip(*linear_sum_assignment(gated), strict=True):
            if not inside[i, j]:
                continue
            matched_a.add(int(i))
            matched_b.add(int(j))
            rivals_row = inside[i] & (cost[i] <= cost[i, j] + config.ambiguity_margin)
            rivals_col = inside[:, j] & (cost[:, j] <= cost[i, j] + config.ambiguity_margin)
            ambiguous = bool(rivals_row.sum() > 1 or rivals_col.sum() > 1)
            (u_a, v_a), (u_b, v_b) = side_a.uv(i), side_b.uv(j)
            out.append(
                {
                    **base,
                    "detection_id_a": int(ids_a[i]),
                    "detection_id_b": int(ids_b[j]),
                    "u_a_px": u_a,
                    "v_a_px": v_a,
                    "u_b_px": u_b,
                    "v_b_px": v_b,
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
    lonely_a = [i for i in range(n_a) if i not in matched_a]
    lonely_b = [j for j in range(n_b) if j not in matched_b]
    split, used_a, used_b = _split_rows(
        base, fundamental, pencil, side_a, side_b, lonely_a, lonely_b
    )
    out.extend(split)
    lonely_a = [i for i in lonely_a if i not in used_a]
    lonely_b = [j for j in lonely_b if j not in used_b]
    out.extend(
        _lone_rows(
            base,
            side_a.take(np.array(lonely_a, dtype=np.int64)),
            "a",
            "single_view",
            inside.sum(axis=1)[lonely_a],
        )
    )
    out.extend(
        _lone_rows(
            base,
            side_b.take(np.array(lonely_b, dtype=np.int64)),
            "b",
            "single_view",
            inside.sum(axis=0)[lonely_b],
        )
    )
    return out
