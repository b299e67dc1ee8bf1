"""Bundle adjustment of the sphere rig: reprojection errors in both images, least squares.

Camera 0 is the rig frame; the unknowns are camera 1's pose and either the target's positions
(known layout: the result is metric) or free sphere centres (the baseline length fixed).
Intrinsics are held at their board calibration. Solved by ``scipy.optimize.least_squares``.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

from fragtrack.camera import distort_normalized
from fragtrack.records import Camera


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation minimising ``‖R source + t − target‖`` for (N, 3) points."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, ct - rotation @ cs


def _project(camera: Camera, points_cam: np.ndarray) -> np.ndarray:
    xy = points_cam[:, :2] / points_cam[:, 2:3]
    xy_d = distort_normalized(xy, camera.dist)
    return np.column_stack([camera.fx * xy_d[:, 0] + camera.cx, camera.fy * xy_d[:, 1] + camera.cy])


def _rotation(rvec: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]


def _rvec(rotation: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))[0].ravel()


def adjust_with_layout(
    cam0: Camera,
    cam1: Camera,
    uv0: np.ndarray,
    uv1: np.ndarray,
    rotation: np.ndarray,
    translation: np.ndarray,
    points: np.ndarray,
    positions: np.ndarray,
    layout: np.ndarray,
    layout_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, np.ndarray]]:
    """Metric adjustment: camera 1's pose and every target position; the layout is exact."""
    ids = [int(p) for p in np.unique(positions)]
    start = [_rvec(rotation), translation]
    for index in ids:
        sel = positions == index
        r_p, t_p = kabsch(layout[layout_index[sel]], points[sel])
        start += [_rvec(r_p), t_p]
    x_start = np.concatenate(start)
    slot = {index: k for k, index in enumerate(ids)}
    rows = np.array([slot[int(p)] for p in positions])
    model = layout[layout_index]

    def points_of(x: np.ndarray) -> np.ndarray:
        out = np.empty((len(rows), 3))
        for k in range(len(ids)):
            sel = rows == k
            base = 6 + 6 * k
            out[sel] = model[sel] @ _rotation(x[base : base + 3]).T + x[base + 3 : base + 6]
        return out

    def residual(x: np.ndarray) -> np.ndarray:
        p0 = points_of(x)
        p1 = p0 @ _rotation(x[:3]).T + x[3:6]
        return np.concatenate(
            [(_project(cam0, p0) - uv0).ravel(), (_project(cam1, p1) - uv1).ravel()]
        )

    solution = least_squares(residual, x_start, method="lm", xtol=1e-12, ftol=1e-12)
    x = solution.x
    targets = {index: x[6 + 6 * k : 12 + 6 * k] for k, index in enumerate(ids)}
    return _rotation(x[:3]), x[3:6], points_of(x), targets


def adjust_free(
    cam0: Camera,
    cam1: Camera,
    uv0: np.ndarray,
    uv1: np.ndarray,
    rotation: np.ndarray,
    translation: np.ndarray,
    points: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adjustment with free sphere centres; the baseline length (the scale) is held fixed."""
    length = float(np.linalg.norm(translation))
    t0 = translation / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(t0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(t0, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t0, e1)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = t0 + x[3] * e1 + x[4] * e2
        return _rotation(x[:3]), length * t / np.linalg.norm(t), x[5:].reshape(-1, 3)

    def residual(x: np.ndarray) -> np.ndarray:
        r, t, p0 = unpack(x)
        p1 = p0 @ r.T + t
        return np.concatenate(
            [(_project(cam0, p0) - uv0).ravel(), (_project(cam1, p1) - uv1).ravel()]
        )

    x_start = np.concatenate([_rvec(rotation), [0.0, 0.0], points.ravel()])
    solution = least_squares(residual, x_start, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12)
    return unpack(solution.x)
