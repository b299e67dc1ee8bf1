"""Statistics of an experiment's fragments: size distributions, their fits, totals, directions.

Distributions are fitted by maximum likelihood to the individual fragment values (no
binning):

* Weibull on the masses, ``P(M > m) = exp(−(m / λ)^k)``; fitted to the equivalent diameters
  the same form is the Rosin–Rammler distribution of sizes;
* Grady's exponential on the masses, ``P(M > m) = exp(−m / μ)`` (Grady & Kipp 1985), whose
  maximum-likelihood ``μ`` is the mean mass.

Parameter uncertainties are the asymptotic (Fisher-information) standard errors. Totals add
independent per-fragment standard uncertainties in quadrature.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

EULER_GAMMA = 0.5772156649015329
WEIBULL_SHAPE_VARIANCE = 6.0 / np.pi**2
"""``n var(k̂) / k²`` of the Weibull maximum-likelihood shape."""
WEIBULL_SCALE_VARIANCE = 1.0 + 6.0 * (1.0 - EULER_GAMMA) ** 2 / np.pi**2
"""``n k² var(λ̂) / λ²`` of the Weibull maximum-likelihood scale."""
MIN_FIT_VALUES = 3


@dataclass(frozen=True)
class Cumulative:
    """An empirical cumulative distribution of positive values (sorted ascending).

    Attributes
    ----------
    values : ndarray
        The sorted values.
    number_below : ndarray
        Fraction of the fragments with a value ≤ each one.
    mass_below : ndarray
        Fraction of the total mass in the fragments with a value ≤ each one.
    """

    values: np.ndarray
    number_below: np.ndarray
    mass_below: np.ndarray


@dataclass(frozen=True)
class WeibullFit:
    """``P(X > x) = exp(−(x / scale)^shape)`` with standard errors, over ``n`` values."""

    shape: float
    scale: float
    shape_sigma: float
    scale_sigma: float
    n: int

    def survival(self, x: np.ndarray) -> np.ndarray:
        return np.exp(-((np.asarray(x, np.float64) / self.scale) ** self.shape))


@dataclass(frozen=True)
class ExponentialFit:
    """Grady's ``P(X > x) = exp(−x / mean)`` with the mean's standard error, over ``n``."""

    mean: float
    mean_sigma: float
    n: int

    def survival(self, x: np.ndarray) -> np.ndarray:
        return np.exp(-np.asarray(x, np.float64) / self.mean)


@dataclass(frozen=True)
class Total:
    """A sum over fragments with its standard uncertainty and the count it covers."""

    value: float
    sigma: float
    n: int


def _positive(values: np.ndarray) -> np.ndarray:
    x = np.asarray(values, np.float64)
    return x[np.isfinite(x) & (x > 0)]


def cumulative(values: np.ndarray, masses: np.ndarray | None = None) -> Cumulative:
    """The cumulative distribution of the finite positive ``values`` (by number and, with
    ``masses`` of the same fragments, by mass; else by the values themselves)."""
    x = np.asarray(values, np.float64)
    m = x if masses is None else np.asarray(masses, np.float64)
    keep = np.isfinite(x) & (x > 0) & np.isfinite(m)
    order = np.argsort(x[keep], kind="stable")
    x, m = x[keep][order], m[keep][order]
    n = len(x)
    total = float(np.sum(m))
    return Cumulative(
        values=x,
        number_below=np.arange(1, n + 1) / n if n else np.empty(0),
        mass_below=np.cumsum(m) / total if n and total > 0 else np.zeros(n),
    )


def fit_weibull(values: np.ndarray) -> WeibullFit | None:
    """Maximum-likelihood Weibull of the finite positive ``values`` (None below three, or
    when they are all equal).

    The shape solves ``Σ xᵏ ln x / Σ xᵏ − 1/k = mean(ln x)``; the scale is then
    ``(mean xᵏ)^(1/k)``.
    """
    x = _positive(values)
    if len(x) < MIN_FIT_VALUES or np.ptp(x) <= 0:
        return None
    y = np.log(x / np.max(x))  # scale-free: the shape equation is the same, no overflow
    mean_log = float(np.mean(y))

    def equation(k: float) -> float:
        w = np.exp(k * y)
        return float(np.sum(w * y) / np.sum(w) - 1.0 / k - mean_log)

    low, high = 1e-3, 1.0
    while equation(high) < 0 and high < 1e4:
        high *= 2.0
    shape = float(brentq(equation, low, high, xtol=1e-12))
    scale = float(np.max(x) * np.mean(np.exp(shape * y)) ** (1.0 / shape))
    n = len(x)
    return WeibullFit(
        shape=shape,
        scale=scale,
        shape_sigma=shape * float(np.sqrt(WEIBULL_SHAPE_VARIANCE / n)),
        scale_sigma=scale / shape * float(np.sqrt(WEIBULL_SCALE_VARIANCE / n)),
        n=n,
    )


def fit_exponential(values: np.ndarray) -> ExponentialFit | None:
    """Maximum-likelihood exponential (Grady) of the finite positive ``values`` (None below
    three)."""
    x = _positive(values)
    if len(x) < MIN_FIT_VALUES:
        return None
    mean = float(np.mean(x))
    return ExponentialFit(mean=mean, mean_sigma=mean / float(np.sqrt(len(x))), n=len(x))


def ks_distance(values: np.ndarray, survival: np.ndarray) -> float:
    """Kolmogorov–Smirnov distance between the sorted ``values``' empirical distribution
    and a model given by its survival function at those values."""
    n = len(values)
    if n == 0:
        return float("nan")
    model = 1.0 - np.asarray(survival, np.float64)
    above = np.arange(1, n + 1) / n - model
    below = model - np.arange(0, n) / n
    return float(max(np.max(above), np.max(below)))


def total(values: np.ndarray, sigmas: np.ndarray) -> Total:
    """The sum of the finite ``values`` and the quadrature sum of their ``sigmas`` (a value
    whose sigma is not finite counts in the sum, its uncertainty is then NaN)."""
    v = np.asarray(values, np.float64)
    s = np.asarray(sigmas, np.float64)
    keep = np.isfinite(v)
    return Total(
        value=float(np.sum(v[keep])),
        sigma=float(np.sqrt(np.sum(s[keep] ** 2))),
        n=int(np.sum(keep)),
    )


def launch_directions(
    velocity_mm_s: np.ndarray, gravity_mm_s2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (degrees) of launch velocities (``(N, 3)``, rig frame).

    Elevation is the angle above the horizontal plane (perpendicular to ``gravity_mm_s2``);
    azimuth is measured in that plane from the rig's X axis projected into it (its Z axis
    when X is vertical), towards ``up × X``, in (−180°, 180°].
    """
    g = np.asarray(gravity_mm_s2, np.float64)
    up = -g / np.linalg.norm(g)
    reference = np.array([1.0, 0.0, 0.0])
    if abs(float(reference @ up)) > 0.99:
        reference = np.array([0.0, 0.0, 1.0])
    east = reference - (reference @ up) * up
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    v = np.atleast_2d(np.asarray(velocity_mm_s, np.float64))
    speed = np.linalg.norm(v, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        elevation = np.degrees(np.arcsin(np.clip(v @ up / speed, -1.0, 1.0)))
    azimuth = np.degrees(np.arctan2(v @ north, v @ east))
    return azimuth, elevation
