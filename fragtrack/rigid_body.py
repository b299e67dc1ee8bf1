"""Torque-free rotation of a rigid body: constant angular momentum, not constant ω.

A fragment in flight feels no torque (air drag aside), so its angular momentum
``L = R J Rᵀ ω`` is constant in the rig frame while its body-frame angular velocity ``w``
follows Euler's equations ``J ẇ = (J w) × w``. Only a spin about a principal axis of ``J``,
or a body of isotropic inertia, keeps ``ω`` constant; any other body tumbles: its ``ω``
wanders over the body at a rate of the order of the spin itself.

:func:`torque_free_rotations` integrates the orientation (a quaternion) and ``w`` together
with fourth-order Runge–Kutta steps, each turning the body by at most :data:`MAX_STEP_RAD`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from fragtrack.compiled import compiled
from fragtrack.errors import InputError

MAX_STEP_RAD = 0.02
"""Largest turn of one integration step; the error per step is of order its fifth power
(~1e-10 rad here)."""


@compiled
def _derivative(q: np.ndarray, w: np.ndarray, inertia: np.ndarray, inverse: np.ndarray):
    """``(q̇, ẇ)``: ``q̇ = ½ q ⊗ (0, w)`` and Euler's equations, both in the body frame."""
    dq = np.empty(4)
    dq[0] = -0.5 * (q[1] * w[0] + q[2] * w[1] + q[3] * w[2])
    dq[1] = 0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1])
    dq[2] = 0.5 * (q[0] * w[1] + q[3] * w[0] - q[1] * w[2])
    dq[3] = 0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0])
    momentum = inertia @ w
    cross = np.empty(3)
    cross[0] = momentum[1] * w[2] - momentum[2] * w[1]
    cross[1] = momentum[2] * w[0] - momentum[0] * w[2]
    cross[2] = momentum[0] * w[1] - momentum[1] * w[0]
    return dq, inverse @ cross


@compiled
def _integrate(
    q0: np.ndarray,
    w0: np.ndarray,
    inertia: np.ndarray,
    inverse: np.ndarray,
    times: np.ndarray,
    max_step: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Quaternions (N, 4) and body rates (N, 3) at ``times`` (N,), all of one sign and in
    order of increasing magnitude, from ``(q0, w0)`` at 0."""
    n = times.shape[0]
    qs = np.empty((n, 4))
    ws = np.empty((n, 3))
    q = q0.copy()
    w = w0.copy()
    t = 0.0
    for i in range(n):
        span = times[i] - t
        steps = max(1, int(np.ceil(abs(span) * np.sqrt(w @ w) / max_step)))
        h = span / steps
        for _ in range(steps):
            k1q, k1w = _derivative(q, w, inertia, inverse)
            k2q, k2w = _derivative(q + 0.5 * h * k1q, w + 0.5 * h * k1w, inertia, inverse)
            k3q, k3w = _derivative(q + 0.5 * h * k2q, w + 0.5 * h * k2w, inertia, inverse)
            k4q, k4w = _derivative(q + h * k3q, w + h * k3w, inertia, inverse)
            q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
            w = w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
            q = q / np.sqrt(q @ q)
        t = times[i]
        qs[i] = q
        ws[i] = w
    return qs, ws


def _matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of (N, 4) unit quaternions ``(w, x, y, z)``."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a (3, 3) rotation."""
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def check_inertia(inertia: np.ndarray, field: str = "inertia") -> np.ndarray:
    """``inertia`` as a (3, 3) float array, or :class:`~fragtrack.errors.InputError` when it
    is not symmetric positive definite with principal moments that obey the triangle
    inequality (those of any real body do)."""
    matrix = np.asarray(inertia, dtype=np.float64)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise InputError(f"is {inertia!r}", field=field, expected="a finite (3, 3) matrix")
    if not np.allclose(matrix, matrix.T, rtol=1e-9, atol=1e-12 * np.abs(matrix).max()):
        raise InputError("is not symmetric", field=field, expected="a symmetric inertia tensor")
    moments = np.linalg.eigvalsh(matrix)
    if moments[0] <= 0 or moments[0] + moments[1] < moments[2] * (1 - 1e-9):
        raise InputError(
            f"has principal moments {moments.tolist()}",
            field=field,
            expected="positive moments with I1 + I2 ≥ I3 (a real body's)",
        )
    return matrix


def integrate_motion(
    omega0_rad_s: np.ndarray,
    inertia: np.ndarray,
    times_s: np.ndarray,
    rotation0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`torque_free_motion` without checking its arguments (for fits that call it
    many times with arguments they built)."""
    start = np.eye(3) if rotation0 is None else rotation0
    times = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
    q0 = np.array([1.0, 0.0, 0.0, 0.0]) if rotation0 is None else _quaternion(start)
    w0 = start.T @ omega0_rad_s
    inverse = np.linalg.inv(inertia)
    quaternions = np.empty((len(times), 4))
    body = np.empty((len(times), 3))
    for side in (times >= 0, times < 0):
        chosen = np.flatnonzero(side)
        if len(chosen) == 0:
            continue
        order = chosen[np.argsort(np.abs(times[chosen]), kind="stable")]
        q, w = _integrate(q0, w0, inertia, inverse, times[order], MAX_STEP_RAD)
        quaternions[order], body[order] = q, w
    rotations = _matrices(quaternions)
    return rotations, np.einsum("nij,nj->ni", rotations, body)


def torque_free_motion(
    omega0_rad_s: np.ndarray,
    inertia: np.ndarray,
    times_s: np.ndarray,
    rotation0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Orientations and angular velocities of a torque-free body.

    Parameters
    ----------
    omega0_rad_s : (3,) ndarray
        Angular velocity at ``t = 0``, rig frame.
    inertia : (3, 3) ndarray
        Inertia tensor in the object frame (any scale: only its ratios matter).
    times_s : (N,) ndarray
        Times from ``t = 0``, of either sign, in any order.
    rotation0 : (3, 3) ndarray, optional
        ``rig_from_object`` at ``t = 0``; the identity by default.

    Returns
    -------
    rotations : (N, 3, 3) ndarray
        ``rig_from_object`` at the times.
    omegas : (N, 3) ndarray
        Angular velocity at the times, rig frame.

    Examples
    --------
    >>> import numpy as np
    >>> rotations, omegas = torque_free_motion(
    ...     np.array([0.0, 0.0, 100.0]), np.diag([1.0, 2.0, 3.0]), np.array([0.01])
    ... )
    >>> bool(np.allclose(omegas, [[0.0, 0.0, 100.0]]))  # about a principal axis: steady
    True
    """
    matrix = check_inertia(inertia)
    omega0 = np.asarray(omega0_rad_s, dtype=np.float64)
    if omega0.shape != (3,) or not np.all(np.isfinite(omega0)):
        raise InputError(f"is {omega0_rad_s!r}", field="omega0_rad_s", expected="(3,) finite")
    start = None if rotation0 is None else np.asarray(rotation0, dtype=np.float64)
    return integrate_motion(omega0, matrix, times_s, start)
