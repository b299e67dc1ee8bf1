"""Free flight of one fragment: a parabola under gravity through the whole track, with the
silhouette centroid's spin-periodic wobble as structured error.

A fragment in flight is a rigid body: its centre of mass follows
``c(t) = p0 + v0 τ + ½ g τ²`` (``τ = t − t0``, ``t0`` the track's first measured frame). The
measured centre of a turning fragment (its silhouette centroid, triangulated) sits off the
centre of mass by an offset that turns with it: periodic at the spin rate ω and its
harmonics. Short local fits follow that wobble; one fit over the whole track does not, and
modelling the wobble removes what is left of it:

    c_k = p0 + v0 τ_k + ½ g τ_k² + Σ_h [A_h cos(h ω τ_k) + B_h sin(h ω τ_k)] + e_k

With ``g`` known (the rig's gravity) the model is linear in ``p0, v0, A_h, B_h`` for a given
ω; ω is found by a search over the frequencies the track can resolve (at least half a turn
within it, at most a quarter of the frame rate), and the wobble terms are kept only where
they lower the Bayesian information criterion. Outliers are down-weighted (Huber). The
standard uncertainties are heteroskedasticity- and autocorrelation-consistent (Newey–West):
what is left of the wobble is correlated from frame to frame, and plain least squares would
understate the uncertainty. They also carry the spread of ``p0, v0`` over the wobble models
tried, weighted by their evidence ``exp(−ΔBIC / 2)``: the chosen frequency is itself uncertain.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fragtrack.errors import InputError

HARMONICS = 2
"""Wobble harmonics of the spin rate in the model (the centroid offset of a turning body is
periodic in its orientation; its first two harmonics carry most of it)."""
HUBER_K = 1.345
MIN_FRAMES = 8
_GRID = 160
_REFINE = 24
_ITERATIONS = 4


@dataclass(frozen=True, eq=False)
class FreeFlight:
    """The fitted free flight of one fragment (rig frame, mm and s).

    Attributes
    ----------
    t0_s : float
        Reference time: the first measured frame of the track.
    position_mm, velocity_mm_s : (3,) ndarray
        Centre of mass and its velocity at ``t0_s`` (the launch velocity).
    acceleration_mm_s2 : (3,) ndarray
        Gravity as used (known), or as fitted.
    covariance : (6, 6) ndarray
        Of ``(position_mm, velocity_mm_s)`` (HAC, mm² and mm²/s²).
    wobble_rad_s : float
        Angular frequency of the modelled wobble (NaN when no wobble term was kept).
    wobble_mm : float
        RMS of the modelled wobble (0 without).
    residual_mm : float
        RMS of what the model leaves (3D).
    frames : int
        Frames fitted.
    """

    t0_s: float
    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    acceleration_mm_s2: np.ndarray
    covariance: np.ndarray
    wobble_rad_s: float
    wobble_mm: float
    residual_mm: float
    frames: int

    @property
    def velocity_sigma_mm_s(self) -> np.ndarray:
        """Standard uncertainty of each launch velocity component."""
        return np.sqrt(np.diag(self.covariance)[3:])

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) velocity of the centre of mass at times ``t_s``."""
        tau = np.asarray(t_s, dtype=np.float64)[:, None] - self.t0_s
        return self.velocity_mm_s[None, :] + self.acceleration_mm_s2[None, :] * tau

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) position of the centre of mass at times ``t_s``."""
        tau = np.asarray(t_s, dtype=np.float64)[:, None] - self.t0_s
        return (
            self.position_mm[None, :]
            + self.velocity_mm_s[None, :] * tau
            + 0.5 * self.acceleration_mm_s2[None, :] * tau**2
        )

    def speed(self) -> tuple[float, float]:
        """Launch speed and its standard uncertainty (first order)."""
        speed = float(np.linalg.norm(self.velocity_mm_s))
        if speed == 0.0:
            return 0.0, float(np.sqrt(np.trace(self.covariance[3:, 3:]) / 3.0))
        direction = self.velocity_mm_s / speed
        return speed, float(np.sqrt(direction @ self.covariance[3:, 3:] @ direction))


def _design(tau: np.ndarray, omega: float | None) -> np.ndarray:
    columns = [np.ones_like(tau), tau]
    if omega is not None:
        for h in range(1, HARMONICS + 1):
            columns += [np.cos(h * omega * tau), np.sin(h * omega * tau)]
    return np.column_stack(columns)


def _weighted_fit(design: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    root = np.sqrt(weights)[:, None]
    coefficients, *_ = np.linalg.lstsq(design * root, target * root, rcond=None)
    return coefficients


def _plain_fit(design: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals and unit weights of a least-squares fit (the coarse frequency search)."""
    coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
    return target - design @ coefficients, np.ones(len(target))


def _robust_fit(
    design: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Huber IRLS on the 3D residual; returns coefficients, residuals and weights."""
    weights = np.ones(len(target))
    for _ in range(_ITERATIONS):
        coefficients = _weighted_fit(design, target, weights)
        residual = target - design @ coefficients
        norm = np.linalg.norm(residual, axis=1)
        scale = 1.4826 * np.median(norm) + 1e-12
        ratio = norm / (HUBER_K * scale)
        weights = np.where(ratio <= 1.0, 1.0, 1.0 / np.maximum(ratio, 1e-12))
    coefficients = _weighted_fit(design, target, weights)
    return coefficients, target - design @ coefficients, weights


def _bic(residual: np.ndarray, weights: np.ndarray, parameters: int) -> float:
    n = residual.size
    rss = float(np.sum(weights[:, None] * residual**2)) + 1e-300
    return n * np.log(rss / n) + parameters * np.log(n)


def _covariance(
    design: np.ndarray,
    tau: np.ndarray,
    omega: float | None,
    coefficients: np.ndarray,
    residual: np.ndarray,
    weights: np.ndarray,
) -> np.ndarray:
    """HAC (Newey–West, Bartlett kernel, degrees-of-freedom corrected) covariance of
    ``(p0, v0)``, the wobble frequency counted as a parameter shared by the three axes (its
    uncertainty widens theirs), scaled up to the independent-error covariance where that is
    larger."""
    n, k = design.shape
    columns = 3 * k + (0 if omega is None else 1)
    jacobian = np.zeros((3, n, columns))
    for axis in range(3):
        jacobian[axis, :, axis * k : (axis + 1) * k] = design
        if omega is not None:
            slope = np.zeros(n)
            for h in range(1, HARMONICS + 1):
                a, b = coefficients[2 * h, axis], coefficients[2 * h + 1, axis]
                slope += h * tau * (-a * np.sin(h * omega * tau) + b * np.cos(h * omega * tau))
            jacobian[axis, :, -1] = slope
    weighted = jacobian * weights[None, :, None]
    bread = np.linalg.pinv(np.einsum("anc,and->cd", weighted, jacobian))
    lag = max(1, int(np.ceil(n ** (1.0 / 3.0))))
    meat = np.zeros((columns, columns))
    for axis in range(3):
        scores = weighted[axis] * residual[:, axis, None]
        meat += scores.T @ scores
        for step in range(1, lag + 1):
            gamma = scores[step:].T @ scores[:-step]
            meat += (1.0 - step / (lag + 1.0)) * (gamma + gamma.T)
    dof = max(3 * n - columns, 1)
    order = [axis * k for axis in range(3)] + [axis * k + 1 for axis in range(3)]
    hac = (bread @ meat @ bread * (3 * n / dof))[np.ix_(order, order)]
    # never below the covariance of independent errors: Newey–West is biased low in tracks
    # of a few hundred frames, and most so where the residual is nearly white
    iid = (bread * float(np.sum((weights[:, None] * residual) ** 2)) / dof)[np.ix_(order, order)]
    return hac * max(1.0, float(np.trace(iid) / np.trace(hac)))


def _selection_spread(candidates: list[tuple], best: tuple) -> np.ndarray:
    """(6, 6) covariance of ``(p0, v0)`` across the wobble models tried, weighted by their
    BIC evidence ``exp(−ΔBIC / 2)``: what choosing one frequency hides of the others."""
    scores = np.array([candidate[0] for candidate in candidates])
    weights = np.exp(-(scores - scores.min()) / 2.0)
    weights /= weights.sum()
    chosen = np.concatenate([best[2][0], best[2][1]])
    spread = np.zeros((6, 6))
    for weight, candidate in zip(weights, candidates, strict=True):
        offset = np.concatenate([candidate[2][0], candidate[2][1]]) - chosen
        spread += weight * np.outer(offset, offset)
    return spread


def fit_free_flight(
    t_s: np.ndarray,
    positions_mm: np.ndarray,
    gravity_mm_s2: np.ndarray,
    *,
    fps: float | None = None,
) -> FreeFlight:
    """Fit the free flight of one fragment to its measured centres.

    Parameters
    ----------
    t_s : (N,) ndarray
        Times of the measured frames (s), increasing.
    positions_mm : (N, 3) ndarray
        Measured centres (rig frame, mm): silhouette centroids, or corrected centres.
    gravity_mm_s2 : (3,) ndarray
        Gravity in the rig frame.
    fps : float, optional
        Frame rate, for the highest wobble frequency searched (default from ``t_s``).

    Returns
    -------
    FreeFlight

    Raises
    ------
    InputError
        Fewer than :data:`MIN_FRAMES` finite samples, or arrays of the wrong shape.

    Examples
    --------
    >>> t = np.arange(200) / 12500.0
    >>> g = np.array([0.0, 9810.0, 0.0])
    >>> v0 = np.array([2000.0, -500.0, 100.0])
    >>> true = np.array([1.0, 2.0, 300.0]) + np.outer(t, v0) + 0.5 * np.outer(t**2, g)
    >>> fit = fit_free_flight(t, true, g)
    >>> bool(np.allclose(fit.velocity_mm_s, [2000.0, -500.0, 100.0]))
    True
    """
    t = np.asarray(t_s, dtype=np.float64)
    points = np.asarray(positions_mm, dtype=np.float64)
    gravity = np.asarray(gravity_mm_s2, dtype=np.float64)
    if t.ndim != 1 or points.shape != (len(t), 3) or gravity.shape != (3,):
        raise InputError(
            f"has shapes {t.shape}, {points.shape}, {gravity.shape}",
            field="t_s, positions_mm, gravity_mm_s2",
            expected="(N,), (N, 3) and (3,)",
        )
    finite = np.isfinite(t) & np.all(np.isfinite(points), axis=1)
    t, points = t[finite], points[finite]
    if len(t) < MIN_FRAMES:
        raise InputError(
            f"has {len(t)} measured frames", field="positions_mm", expected=f"≥ {MIN_FRAMES}"
        )
    order = np.argsort(t)
    t, points = t[order], points[order]
    t0 = float(t[0])
    tau = t - t0
    target = points - 0.5 * tau[:, None] ** 2 * gravity[None, :]
    base = _design(tau, None)
    coefficients, residual, weights = _robust_fit(base, target)
    best = (_bic(residual, weights, base.shape[1] * 3), None, coefficients, residual, weights)
    candidates = [best]
    grid = _frequencies(tau, fps)
    if len(grid):
        step = float(grid[1] / grid[0]) if len(grid) > 1 else 1.0
        coarse = [_bic(*_plain_fit(_design(tau, omega), target), 0) for omega in grid]
        centre = float(grid[int(np.argmin(coarse))])
        for omega in np.geomspace(centre / step, centre * step, _REFINE):
            design = _design(tau, omega)
            fit = _robust_fit(design, target)
            score = _bic(fit[1], fit[2], design.shape[1] * 3)
            candidates.append((score, float(omega), *fit))
            if score < best[0]:
                best = (score, float(omega), *fit)
    _, omega, coefficients, residual, weights = best
    design = _design(tau, omega)
    covariance = _covariance(design, tau, omega, coefficients, residual, weights)
    covariance += _selection_spread(candidates, best)
    wobble = design[:, 2:] @ coefficients[2:] if omega is not None else np.zeros_like(points)
    return FreeFlight(
        t0_s=t0,
        position_mm=coefficients[0].copy(),
        velocity_mm_s=coefficients[1].copy(),
        acceleration_mm_s2=gravity.copy(),
        covariance=covariance,
        wobble_rad_s=float("nan") if omega is None else float(omega),
        wobble_mm=float(np.sqrt(np.mean(np.sum(wobble**2, axis=1)))),
        residual_mm=float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))),
        frames=len(t),
    )


def _frequencies(tau: np.ndarray, fps: float | None) -> np.ndarray:
    """The wobble frequencies searched: half a turn within the track at the slowest (below
    that a wobble cannot be told from the motion), a quarter of the frame rate at the
    fastest; a log grid (refined around its best by the caller)."""
    duration = float(tau[-1] - tau[0])
    if duration <= 0:
        return np.empty(0)
    rate = fps if fps else 1.0 / float(np.median(np.diff(tau)))
    low, high = np.pi / duration, 2.0 * np.pi * rate / 4.0
    if high <= low:
        return np.empty(0)
    return np.geomspace(low, high, _GRID)


FLIGHT_VELOCITY = ["vx_flight_mm_s", "vy_flight_mm_s", "vz_flight_mm_s"]
_CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
LAUNCH_COLUMNS = (
    "launch_t_s",
    "vx_launch_mm_s",
    "vy_launch_mm_s",
    "vz_launch_mm_s",
    "vx_launch_sigma_mm_s",
    "vy_launch_sigma_mm_s",
    "vz_launch_sigma_mm_s",
    "speed_launch_mm_s",
    "speed_launch_sigma_mm_s",
    "wobble_rad_s",
    "flight_residual_mm",
)
"""The fragments-table columns of a fit (:func:`launch_columns`)."""


def flight_of_track(
    rows: pd.DataFrame, gravity_mm_s2: np.ndarray, fps: float | None = None
) -> tuple[pd.DataFrame, FreeFlight | None]:
    """One track's rows with the velocity of its free-flight fit in every row, and the fit.

    Two measurements of the centre's path are fitted: the centres (``x_centre_mm…``: the
    hull's or SfM's centre of mass where there is one) and the triangulated silhouette
    centroids (``x_raw_mm…``); the fit with the smaller launch-velocity uncertainty is kept
    (an SfM centre that jitters with its poses, a centroid whose wobble spans less than a
    turn). The two fits carry different biases of the same path, so their difference is
    added to the kept fit's covariance as its systematic part (the residuals alone see
    noise, not a bias that drifts smoothly along the track). A track with fewer than
    :data:`MIN_FRAMES` measured rows gets no fit.
    """
    out = rows.copy()
    measured = out[out["status"] == "measured"]
    t = measured["t_s"].to_numpy(np.float64)
    fits = []
    for columns in (_CENTRE, _RAW):
        points = measured[columns].to_numpy(np.float64)
        usable = np.all(np.isfinite(points), axis=1)
        if int(usable.sum()) >= MIN_FRAMES:
            fits.append(fit_free_flight(t[usable], points[usable], gravity_mm_s2, fps=fps))
    if not fits:
        out[FLIGHT_VELOCITY] = np.nan
        return out, None
    fit = min(fits, key=lambda f: float(np.trace(f.covariance[3:, 3:])))
    if len(fits) == 2:
        shift = np.concatenate(
            [
                fits[0].position_mm - fits[1].position_mm,
                fits[0].velocity_mm_s - fits[1].velocity_mm_s,
            ]
        )
        fit = dataclasses.replace(fit, covariance=fit.covariance + np.diag(shift**2))
    out[FLIGHT_VELOCITY] = fit.velocity(out["t_s"].to_numpy(np.float64))
    return out, fit


def launch_columns(fit: FreeFlight | None) -> dict[str, float]:
    """The fragments-table values of a fit (NaN without one)."""
    if fit is None:
        return dict.fromkeys(LAUNCH_COLUMNS, float("nan"))
    speed, speed_sigma = fit.speed()
    sigma = fit.velocity_sigma_mm_s
    return {
        "launch_t_s": fit.t0_s,
        "vx_launch_mm_s": float(fit.velocity_mm_s[0]),
        "vy_launch_mm_s": float(fit.velocity_mm_s[1]),
        "vz_launch_mm_s": float(fit.velocity_mm_s[2]),
        "vx_launch_sigma_mm_s": float(sigma[0]),
        "vy_launch_sigma_mm_s": float(sigma[1]),
        "vz_launch_sigma_mm_s": float(sigma[2]),
        "speed_launch_mm_s": speed,
        "speed_launch_sigma_mm_s": speed_sigma,
        "wobble_rad_s": fit.wobble_rad_s,
        "flight_residual_mm": fit.residual_mm,
    }
