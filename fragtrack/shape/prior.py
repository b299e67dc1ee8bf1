"""The shape prior: how much of its two-view hull a fragment fills, with an interval.

A visual hull from two (or a few) views is an upper bound; the true volume is a fraction
``ρ = V_true / V_hull`` of it that depends on the shape and its orientation (π/4·… for smooth
bodies, 1 for a box aligned with the cameras, ~0.5 for an edge-on wedge). ``ρ`` cannot be
measured from the silhouettes alone, but it correlates with what can: how convex and how
rectangular the silhouettes are (also on a log scale of the gap to a rectangle, which resolves
boxes facing the cameras, whose ρ approaches 1), how the hull fills its own convex hull, its
sphericity, and how much the viewing directions change along the track (more directions cut
the hull closer).

The prior is a *linear quantile regression* of ``log ρ`` on those features (standardized),
one fit per quantile (5 %, 50 %, 95 %), by linear programming (scipy HiGHS). It is calibrated
on synthetic fragments (``benchmarks/calibrate_shape_prior.py``: Voronoi cells and rocks in
random orientations, and box-like fragments — cuboids, some with cut corners or edges — aligned
with the cameras, near-aligned or in random orientations, on random tracks through paper-like
rigs) and validated on others (``benchmarks/bench_shape.py``). The calibration is shipped as
data, ``fragtrack/data/shape_prior_v<N>.json``, with its version, the features, their training
ranges and the calibration's provenance. Version 3 (the default) adds smooth lumpy bodies,
flakes, shards and concave pieces in rigs of 250–1000 mm, and an interval margin set by
leaving one family out at a time (:attr:`ShapePrior.interval_margin`); version 2 (boxes and
the features that tell them apart) and version 1 (cells and rocks only) stay loadable with
``shipped_prior(2)`` and ``shipped_prior(1)``. A prior describes its synthetic population:
for a very different one, recalibrate.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
from scipy.optimize import linprog

from fragtrack.errors import CalibrationError, InputError

PRIOR_FORMAT = "fragtrack.shape_prior"
PRIOR_VERSION = 3
SHIPPED_PRIORS = {1: "shape_prior_v1.json", 2: "shape_prior_v2.json", 3: "shape_prior_v3.json"}
"""Shipped calibrations by version (package data under ``fragtrack/data``)."""
SHIPPED_PRIOR = SHIPPED_PRIORS[PRIOR_VERSION]
FEATURES = (
    "solidity",
    "rectangularity",
    "rectangularity_gap_log",
    "aspect",
    "hull_convexity",
    "hull_sphericity",
    "view_spread_deg",
    "view_angle_deg",
)
QUANTILES = (0.05, 0.5, 0.95)


@dataclass(frozen=True, eq=False)
class ShapePrior:
    """A calibrated prior of ``log(V_true / V_hull)`` given hull features.

    Attributes
    ----------
    version : int
        Calibration version (the ``v2`` of the file name).
    features : tuple of str
        Feature names, in the order of the coefficients' columns.
    quantiles : tuple of float
        Levels of the fitted quantiles, ascending (the first and last bound the interval).
    mean, scale : (F,) ndarray
        Standardization of the features: ``z = (x − mean) / scale``.
    low, high : (F,) ndarray
        Range of each feature in the calibration set; inputs are clipped to it.
    coefficients : (Q, F + 1) ndarray
        Per quantile: intercept, then one coefficient per standardized feature.
    interval_margin : float
        Log margin that lowers the lowest and raises the highest quantile, so that the interval
        also holds for shape families the fit did not see (calibrated by leaving one family out
        at a time); 0 for priors calibrated without it.
    provenance : dict
        How the calibration was made (script, seeds, sample counts, validation figures).
    """

    version: int
    features: tuple[str, ...]
    quantiles: tuple[float, ...]
    mean: np.ndarray
    scale: np.ndarray
    low: np.ndarray
    high: np.ndarray
    coefficients: np.ndarray
    interval_margin: float = 0.0
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.features)
        for name in ("mean", "scale", "low", "high"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (n,):
                raise InputError(f"has shape {value.shape}", field=name, expected=f"({n},)")
            object.__setattr__(self, name, value)
        coefficients = np.asarray(self.coefficients, dtype=np.float64)
        if coefficients.shape != (len(self.quantiles), n + 1):
            raise InputError(
                f"has shape {coefficients.shape}",
                field="coefficients",
                expected=f"({len(self.quantiles)}, {n + 1})",
            )
        object.__setattr__(self, "coefficients", coefficients)
        if list(self.quantiles) != sorted(self.quantiles):
            raise InputError(f"are {self.quantiles}", field="quantiles", expected="ascending")
        if not (np.isfinite(self.interval_margin) and self.interval_margin >= 0):
            raise InputError(f"is {self.interval_margin}", field="interval_margin", expected="≥ 0")

    def feature_vector(self, features: Mapping[str, float]) -> tuple[np.ndarray, bool]:
        """(F,) features in this prior's order, clipped to the calibration range, and whether
        any had to be clipped (the prediction is then an extrapolation)."""
        missing = [name for name in self.features if name not in features]
        if missing:
            raise InputError(f"lacks {missing}", field="features", expected=str(self.features))
        x = np.array([float(features[name]) for name in self.features])
        if not np.all(np.isfinite(x)):
            raise InputError(f"are {x}", field="features", expected="finite numbers")
        clipped = np.clip(x, self.low, self.high)
        return clipped, bool(np.any(clipped != x))

    def predict(self, features: Mapping[str, float]) -> tuple[np.ndarray, bool]:
        """Quantiles of ``ρ = V_true / V_hull`` for one hull.

        Returns
        -------
        ratios : (Q,) ndarray
            Ascending quantiles of ρ at :attr:`quantiles` (sorted, so never crossing).
        extrapolated : bool
            A feature lay outside the calibration range.
        """
        x, extrapolated = self.feature_vector(features)
        z = np.concatenate([[1.0], (x - self.mean) / self.scale])
        ratios = np.sort(np.exp(self.coefficients @ z))
        ratios[0] *= np.exp(-self.interval_margin)
        ratios[-1] *= np.exp(self.interval_margin)
        return ratios, extrapolated

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": PRIOR_FORMAT,
            "version": self.version,
            "target": "log(volume_true / volume_hull)",
            "features": list(self.features),
            "quantiles": list(self.quantiles),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "coefficients": self.coefficients.tolist(),
            "interval_margin": self.interval_margin,
            "provenance": self.provenance,
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any], *, source: str = "<prior>") -> ShapePrior:
        """Rebuild a prior from :meth:`to_dict`'s mapping (checks format and version)."""
        if data.get("format") != PRIOR_FORMAT:
            raise InputError(
                f"format is {data.get('format')!r}", path=source, expected=repr(PRIOR_FORMAT)
            )
        try:
            return ShapePrior(
                version=int(data["version"]),
                features=tuple(data["features"]),
                quantiles=tuple(float(q) for q in data["quantiles"]),
                mean=data["mean"],
                scale=data["scale"],
                low=data["low"],
                high=data["high"],
                coefficients=data["coefficients"],
                interval_margin=float(data.get("interval_margin", 0.0)),
                provenance=dict(data.get("provenance", {})),
            )
        except KeyError as exc:
            raise InputError(f"lacks key {exc}", path=source) from exc


def quantile_regression(
    design: np.ndarray,
    target: np.ndarray,
    level: float,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Linear quantile regression by linear programming.

    Minimizes ``Σ wᵢ (level·u⁺ᵢ + (1 − level)·u⁻ᵢ)`` subject to
    ``design @ β + u⁺ − u⁻ = target``.

    Parameters
    ----------
    design : (N, P) ndarray
        Regressors (include a column of ones for an intercept).
    target : (N,) ndarray
    level : float
        Quantile level in (0, 1).
    weights : (N,) ndarray, optional
        Positive weight of each sample (default 1).

    Returns
    -------
    (P,) ndarray
        Coefficients β.
    """
    design = np.asarray(design, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if design.ndim != 2 or target.shape != (design.shape[0],):
        raise InputError(
            f"shapes {design.shape}, {target.shape}", field="design, target", expected="(N,P),(N,)"
        )
    if not 0 < level < 1:
        raise InputError(f"is {level}", field="level", expected="0 < level < 1")
    n, p = design.shape
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (n,) or not np.all(w > 0):
        raise InputError(f"has shape {w.shape}", field="weights", expected=f"({n},) positive")
    cost = np.concatenate([np.zeros(p), level * w, (1.0 - level) * w])
    equality = np.hstack([design, np.eye(n), -np.eye(n)])
    bounds = [(None, None)] * p + [(0, None)] * (2 * n)
    result = linprog(cost, A_eq=equality, b_eq=target, bounds=bounds, method="highs")
    if not result.success:
        raise CalibrationError(f"quantile regression at {level} failed: {result.message}")
    return result.x[:p]


def calibrate(
    feature_rows: Sequence[Mapping[str, float]],
    ratios: Sequence[float],
    *,
    features: Sequence[str] = FEATURES,
    quantiles: Sequence[float] = QUANTILES,
    version: int = PRIOR_VERSION,
    provenance: Mapping[str, Any] | None = None,
    weights: Sequence[float] | None = None,
) -> ShapePrior:
    """Fit a :class:`ShapePrior` to hulls with known true volumes.

    Parameters
    ----------
    feature_rows : sequence of mappings
        Each hull's :attr:`~fragtrack.shape.hull.HullResult.features`.
    ratios : sequence of float
        ``V_true / V_hull`` of each hull.
    features, quantiles, version, provenance
        What the prior uses and records.
    weights : sequence of float, optional
        Weight of each hull in the fit (e.g. to give every shape family the same say).
    """
    names = tuple(features)
    x = np.array([[float(row[name]) for name in names] for row in feature_rows])
    rho = np.asarray(ratios, dtype=np.float64)
    if len(x) != len(rho) or len(rho) < 10 * (len(names) + 1):
        raise CalibrationError(
            f"{len(rho)} ratios for {len(x)} feature rows: need as many, and at least "
            f"{10 * (len(names) + 1)} for {len(names)} features"
        )
    if not np.all(np.isfinite(x)) or not np.all(rho > 0):
        raise CalibrationError("features must be finite and ratios positive")
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale == 0] = 1.0
    design = np.column_stack([np.ones(len(x)), (x - mean) / scale])
    target = np.log(rho)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    coefficients = np.array([quantile_regression(design, target, q, w) for q in quantiles])
    return ShapePrior(
        version=version,
        features=names,
        quantiles=tuple(float(q) for q in quantiles),
        mean=mean,
        scale=scale,
        low=x.min(axis=0),
        high=x.max(axis=0),
        coefficients=coefficients,
        provenance=dict(provenance or {}),
    )


def prior_from_json(text: str, *, source: str = "<prior>") -> ShapePrior:
    """Parse a prior from its JSON text."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"is not JSON: {exc}", path=source) from exc
    return ShapePrior.from_dict(data, source=source)


def prior_to_json(prior: ShapePrior) -> str:
    """The JSON text of a prior (what ``fragtrack/data/shape_prior_v3.json`` holds)."""
    return json.dumps(prior.to_dict(), indent=2) + "\n"


def shipped_prior(version: int = PRIOR_VERSION) -> ShapePrior:
    """A prior shipped with fragtrack (package data ``fragtrack/data/shape_prior_v<N>.json``).

    Parameters
    ----------
    version : int
        One of :data:`SHIPPED_PRIORS`; default the current one.
    """
    if version not in SHIPPED_PRIORS:
        raise InputError(f"is {version!r}", field="version", expected=str(sorted(SHIPPED_PRIORS)))
    resource = resources.files("fragtrack") / "data" / SHIPPED_PRIORS[version]
    prior = prior_from_json(resource.read_text(encoding="utf-8"), source=str(resource))
    if prior.version != version:
        raise InputError(
            f"holds version {prior.version}", path=str(resource), expected=f"version {version}"
        )
    return prior
