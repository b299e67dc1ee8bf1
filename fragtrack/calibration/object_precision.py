"""Object-point precision of a board calibration: the covariance of the object-releasing model.

The paper reports the RMS of the standard deviations of the calibration points in X, Y, Z. They
come from a self-calibrating adjustment in which the board points are unknowns too (Strobl &
Hirzinger's object-releasing method, OpenCV's ``calibrateCameraRO``). Only the covariance of
that adjustment is needed here, at the solution of the ordinary calibration: the normal matrix
``N = JᵀJ`` of the intrinsics, the board poses and the object points is assembled from
``cv2.projectPoints``' Jacobians (sparse: every observation touches the intrinsics, one pose
and one point), the datum is fixed as OpenCV fixes it (all of the first point, all of point
``i_fixed``, the Z of the last point: a similarity), and ``N`` restricted to the free unknowns
is inverted. OpenCV's own adjustment forms the dense Jacobian at every iteration, which takes
~25 s for 36 views of 368 points; this takes well under a second.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from scipy import sparse

from fragtrack.errors import InputError


def object_point_std(
    object_points: np.ndarray,
    image_points: Sequence[np.ndarray],
    rvecs: Sequence[np.ndarray],
    tvecs: Sequence[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    *,
    i_fixed: int,
    fix_k3: bool,
) -> np.ndarray:
    """Standard deviations of every object point in the object-releasing adjustment, mm.

    Parameters
    ----------
    object_points : (M, 3) ndarray
        Nominal board points (mm), the same in every view.
    image_points : sequence of (M, 2) ndarray
        Measured points of each view.
    rvecs, tvecs : sequence of (3,) ndarray
        Board poses of the views (the ordinary calibration's).
    K : (3, 3) ndarray
        Camera matrix.
    dist : (5,) ndarray
        ``(k1, k2, p1, p2, k3)``.
    i_fixed : int
        Index of the second fixed point, in ``[1, M − 2]`` (OpenCV's ``iFixedPoint``).
    fix_k3 : bool
        Whether ``k3`` is held (it is then no unknown).

    Returns
    -------
    (M, 3) ndarray
        ``σ0 · sqrt(diag(N⁻¹))`` of each coordinate (0 for the datum's fixed coordinates), with
        ``σ0² = Σ r² / (2·M·n − u)``, ``u`` the free unknowns.
    """
    points = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    m = len(points)
    n = len(image_points)
    if not 1 <= i_fixed <= m - 2:
        raise InputError(f"is {i_fixed}", field="i_fixed", expected=f"in [1, {m - 2}]")
    if len(rvecs) != n or len(tvecs) != n or n < 1:
        raise InputError(
            f"has {len(rvecs)}/{len(tvecs)} poses for {n} views",
            field="rvecs/tvecs",
            expected="one pose per view",
        )
    n_intr = 8 if fix_k3 else 9
    n_unknowns = n_intr + 6 * n + 3 * m
    base = n_intr + 6 * n
    fixed = [base + c for c in range(3)] + [base + 3 * i_fixed + c for c in range(3)]
    fixed.append(base + 3 * (m - 1) + 2)
    free = np.setdiff1d(np.arange(n_unknowns), fixed)
    params = np.concatenate(
        [
            [K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
            np.asarray(dist, dtype=np.float64).ravel()[: n_intr - 4],
            np.concatenate(
                [
                    np.concatenate([np.ravel(r), np.ravel(t)])
                    for r, t in zip(rvecs, tvecs, strict=True)
                ]
            ),
            points.ravel(),
        ]
    ).astype(np.float64)
    measured = [np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in image_points]
    for _ in range(_ITERATIONS):
        jacobian, residual = _linearize(params, measured, n_intr, m)
        normal = (jacobian.T @ jacobian).toarray()[np.ix_(free, free)]
        gradient = jacobian.T @ residual
        params[free] -= np.linalg.solve(normal, gradient[free])
    jacobian, residual = _linearize(params, measured, n_intr, m)
    normal = (jacobian.T @ jacobian).toarray()[np.ix_(free, free)]
    covariance = np.linalg.inv(normal)
    dof = len(residual) - len(free)
    sigma0_sq = float(residual @ residual) / dof if dof > 0 else float("nan")
    variance = np.zeros(n_unknowns)
    variance[free] = np.diag(covariance)
    return np.sqrt(np.maximum(variance[base:], 0.0) * sigma0_sq).reshape(m, 3)


_ITERATIONS = 3
"""Gauss–Newton steps of the object-releasing adjustment from the ordinary solution (the board
points move by micrometres: one step converges, the others check it)."""


def _linearize(
    params: np.ndarray, measured: list[np.ndarray], n_intr: int, m: int
) -> tuple[sparse.csr_matrix, np.ndarray]:
    """Sparse (2·M·n, u) Jacobian and (2·M·n,) residuals (projected − measured) at ``params``."""
    n = len(measured)
    fx, fy, cx, cy = params[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = np.zeros(5)
    dist[: n_intr - 4] = params[4:n_intr]
    base = n_intr + 6 * n
    points = params[base:].reshape(m, 3)
    rows, cols, vals, residuals = [], [], [], []
    obs_index = np.arange(2 * m)
    for view in range(n):
        rvec = params[n_intr + 6 * view : n_intr + 6 * view + 3]
        tvec = params[n_intr + 6 * view + 3 : n_intr + 6 * view + 6]
        projected, jac = cv2.projectPoints(points, rvec, tvec, K, dist)
        residuals.append((projected.reshape(-1, 2) - measured[view]).ravel())
        rotation = cv2.Rodrigues(rvec)[0]
        # jac columns: rvec (3), tvec (3), fx fy (2), cx cy (2), k1 k2 p1 p2 k3 (5).
        # d(pixel)/d(X_board) = d(pixel)/d(X_cam) · R, and d(pixel)/d(X_cam) = d(pixel)/d(t).
        point = (jac[:, 3:6].reshape(m, 2, 3) @ rotation).reshape(2 * m, 3)
        row0 = 2 * m * view
        for block, first in ((jac[:, 6 : 6 + n_intr], 0), (jac[:, 0:6], n_intr + 6 * view)):
            r, c = np.meshgrid(obs_index, np.arange(block.shape[1]), indexing="ij")
            rows.append((row0 + r).ravel())
            cols.append((first + c).ravel())
            vals.append(block.ravel())
        point_cols = base + 3 * (obs_index[:, None] // 2) + np.arange(3)[None, :]
        rows.append(np.repeat(row0 + obs_index, 3))
        cols.append(point_cols.ravel())
        vals.append(point.ravel())
    jacobian = sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(2 * m * n, base + 3 * m),
    )
    return jacobian, np.concatenate(residuals)
