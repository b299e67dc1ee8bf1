"""The spin of a rotating fragment from its orientations: rate and axis, with uncertainties.

A fragment in free flight turns with constant angular momentum; over the milliseconds of a
track its angular velocity ω is close to constant in the rig frame (exactly so for a spin
about a principal axis), so ``R(t) = exp([ω]ₓ (t − t̄)) R̄``. The rotation vector accumulated
from consecutive increments ``log(R_{k+1} R_kᵀ)`` unwraps any number of turns and gives a
first ω; a least-squares fit of ω and R̄ to the geodesic residuals ``log(R_k R(t_k)ᵀ)``
then refines it. Those residuals are the poses' own errors, independent between frames, so the
fit's covariance (Gauss–Newton, residual variance) gives the standard uncertainties.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from fragtrack.errors import GeometryError, InputError

MAX_STEP_RAD = 0.9 * np.pi
"""The largest turn between two consecutive orientations that can be unwrapped unambiguously."""


@dataclass(frozen=True)
class SpinEstimate:
    """A fragment's angular velocity from its orientations.

    Attributes
    ----------
    rate_rad_s, rate_sigma_rad_s : float
        ``|ω|`` and its standard uncertainty.
    axis : (3,) ndarray
        Unit vector along ω (rig frame; the fragment turns counter-clockwise about it).
    axis_sigma_deg : float
        Standard uncertainty of the axis direction: the RMS angle between the fitted and the
        true axis (a Gaussian error stays within it 63 % of the time).
    residual_rad : float
        RMS misfit of the accumulated rotation to the constant-ω line.
    frames : int
        Orientations used.
    """

    rate_rad_s: float
    rate_sigma_rad_s: float
    axis: np.ndarray
    axis_sigma_deg: float
    residual_rad: float
    frames: int


def estimate_spin(rotations: np.ndarray, t_s: np.ndarray) -> SpinEstimate:
    """Fit a constant angular velocity to orientations ``R(t)`` (rig from object).

    Parameters
    ----------
    rotations : (N, 3, 3) ndarray
        Orientations, N ≥ 3, in increasing time.
    t_s : (N,) ndarray
        Their times (s).

    Returns
    -------
    SpinEstimate

    Raises
    ------
    InputError
        Wrong shapes, fewer than three orientations, or times not increasing.
    GeometryError
        Two consecutive orientations more than :data:`MAX_STEP_RAD` apart (the turn between
        them is ambiguous).

    Examples
    --------
    >>> t = np.arange(10) / 12500.0
    >>> spin = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, 300.0])).as_matrix()
    >>> round(estimate_spin(spin, t).rate_rad_s, 6)
    300.0
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3) or t.shape != (len(rotations),):
        raise InputError(
            f"have shapes {rotations.shape} and {t.shape}",
            field="rotations, t_s",
            expected="(N, 3, 3) and (N,)",
        )
    if len(t) < 3 or not np.all(np.diff(t) > 0):
        raise InputError(
            f"are {len(t)} times", field="t_s", expected="at least 3, strictly increasing"
        )
    steps = Rotation.from_matrix(rotations[1:] @ np.transpose(rotations[:-1], (0, 2, 1)))
    increments = steps.as_rotvec()
    largest = float(np.linalg.norm(increments, axis=1).max())
    if largest > MAX_STEP_RAD:
        raise GeometryError(
            f"consecutive orientations turn by up to {largest:.2f} rad: more than "
            f"{MAX_STEP_RAD:.2f} rad cannot be unwrapped"
        )
    accumulated = np.vstack([np.zeros(3), np.cumsum(increments, axis=0)])
    centred = t - t.mean()
    first = centred @ (accumulated - accumulated.mean(axis=0)) / float(centred @ centred)
    observed = Rotation.from_matrix(rotations)
    # R̄ from the frame nearest the mean time, moved there along the first ω
    nearest = int(np.argmin(np.abs(centred)))
    middle = Rotation.from_rotvec(-centred[nearest] * first) * observed[nearest]

    def residuals(parameters: np.ndarray) -> np.ndarray:
        omega, correction = parameters[:3], parameters[3:]
        model = Rotation.from_rotvec(np.outer(centred, omega)) * (
            Rotation.from_rotvec(correction) * middle
        )
        return (observed * model.inv()).as_rotvec().ravel()

    fit = least_squares(residuals, np.concatenate([first, np.zeros(3)]), method="lm")
    omega = fit.x[:3]
    dof = fit.fun.size - 6
    variance = float(fit.fun @ fit.fun / dof) if dof > 0 else float("nan")
    covariance = np.linalg.pinv(fit.jac.T @ fit.jac)[:3, :3] * variance
    residual = float(np.sqrt(np.mean(np.sum(fit.fun.reshape(-1, 3) ** 2, axis=1))))
    return spin_of(omega, covariance, residual, len(t))


def spin_of(
    omega: np.ndarray, covariance: np.ndarray, residual_rad: float, frames: int
) -> SpinEstimate:
    """The :class:`SpinEstimate` of an angular velocity ω (3,) and its (3, 3) covariance:
    the rate's uncertainty along ω, the axis's as the RMS angle across it."""
    omega = np.asarray(omega, dtype=np.float64)
    rate = float(np.linalg.norm(omega))
    axis = omega / rate if rate > 0 else np.full(3, np.nan)
    # across the axis: the covariance's part perpendicular to it, as an angle
    along = float(axis @ covariance @ axis) if rate > 0 else float("nan")
    across = covariance - np.outer(axis, axis) * along
    return SpinEstimate(
        rate_rad_s=rate,
        rate_sigma_rad_s=float(np.sqrt(max(along, 0.0))) if rate > 0 else float("nan"),
        axis=axis,
        axis_sigma_deg=float(np.degrees(np.sqrt(max(float(np.trace(across)), 0.0)) / rate))
        if rate > 0
        else float("nan"),
        residual_rad=residual_rad,
        frames=frames,
    )


SPIN_COLUMNS = (
    "spin_source",
    "spin_rad_s",
    "spin_sigma_rad_s",
    "spin_axis_x",
    "spin_axis_y",
    "spin_axis_z",
    "spin_axis_sigma_deg",
)
"""The FRAGMENTS columns of a spin estimate."""


def spin_columns(spin: SpinEstimate | None, source: str = "sfm") -> dict[str, float | str]:
    """The :data:`SPIN_COLUMNS` values of a spin from orientations (``source``: ``sfm`` or
    ``tangency``; an empty source and NaN without one)."""
    if spin is None:
        return {"spin_source": "", **dict.fromkeys(SPIN_COLUMNS[1:], float("nan"))}
    return dict(
        zip(
            SPIN_COLUMNS,
            (
                source,
                spin.rate_rad_s,
                spin.rate_sigma_rad_s,
                *(float(v) for v in spin.axis),
                spin.axis_sigma_deg,
            ),
            strict=True,
        )
    )
